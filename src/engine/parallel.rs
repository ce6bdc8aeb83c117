//! Splitting independent work over the cores: rayon's one global pool, bounded by the cores
//! and shared by every measurement running at once (the service's workers do not each start
//! their own threads), results in the items' order.

use rayon::prelude::*;

/// Threads of the shared pool.
pub fn threads() -> usize {
    rayon::current_num_threads()
}

/// `f` of every item, in order (results may borrow from the items).
pub fn map<'a, T: Sync, R: Send>(items: &'a [T], f: impl Fn(&'a T) -> R + Sync + Send) -> Vec<R> {
    items.par_iter().map(f).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn keeps_the_order_of_the_items() {
        let items: Vec<u32> = (0..101).collect();
        let squares = super::map(&items, |x| x * x);
        assert_eq!(squares, items.iter().map(|x| x * x).collect::<Vec<_>>());
        assert!(super::map(&[] as &[u32], |x| *x).is_empty());
    }
}
