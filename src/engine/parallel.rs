//! Splitting independent work over the cores: one scoped thread per core, each taking every
//! n-th item (so work that grows or shrinks along the items is shared evenly), results in the
//! items' order.

/// Threads one measurement uses (the service runs several measurements at once, so no more
/// than a few).
pub fn threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .clamp(1, 8)
}

/// `f` of every item, in order, the items dealt out over [`threads`] like cards.
pub fn map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let workers = threads().min(items.len()).max(1);
    std::thread::scope(|scope| {
        let f = &f;
        let handles: Vec<_> = (0..workers)
            .map(|first| {
                scope.spawn(move || {
                    items
                        .iter()
                        .skip(first)
                        .step_by(workers)
                        .map(f)
                        .collect::<Vec<R>>()
                })
            })
            .collect();
        let mut dealt: Vec<_> = handles
            .into_iter()
            .map(|h| h.join().expect("worker threads do not panic").into_iter())
            .collect();
        (0..items.len())
            .map(|i| {
                dealt[i % workers]
                    .next()
                    .expect("every worker returns its share")
            })
            .collect()
    })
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
