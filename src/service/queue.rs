//! The in-memory queue of job ids waiting for a worker. SQLite is the record of truth; this is
//! its index for the workers plus the admission check that keeps the queue bounded.
//!
//! An upload first reserves a slot (before the slow probe and disk work), then commits it with
//! the job id once the job row is stored. Jobs recovered at start-up are pushed regardless of
//! capacity: they were acknowledged, so they must run.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use uuid::Uuid;

pub struct JobQueue {
    capacity: usize,
    state: Mutex<QueueState>,
    wake: Condvar,
}

struct QueueState {
    waiting: VecDeque<Uuid>,
    reserved: usize,
    closed: bool,
}

/// A held queue slot; dropping it without [`Reservation::commit`] gives the slot back.
pub struct Reservation {
    queue: Arc<JobQueue>,
    committed: bool,
}

impl JobQueue {
    pub fn new(capacity: usize) -> Arc<Self> {
        Arc::new(Self {
            capacity,
            state: Mutex::new(QueueState {
                waiting: VecDeque::new(),
                reserved: 0,
                closed: false,
            }),
            wake: Condvar::new(),
        })
    }

    fn lock(&self) -> MutexGuard<'_, QueueState> {
        self.state.lock().expect("job queue lock")
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Jobs waiting for a worker.
    pub fn depth(&self) -> usize {
        self.lock().waiting.len()
    }

    /// True when an upload arriving now would be refused.
    pub fn is_full(&self) -> bool {
        let state = self.lock();
        state.waiting.len() + state.reserved >= self.capacity
    }

    /// Holds a slot for an upload being stored; `None` when the queue is full.
    pub fn try_reserve(self: &Arc<Self>) -> Option<Reservation> {
        let mut state = self.lock();
        if state.closed || state.waiting.len() + state.reserved >= self.capacity {
            return None;
        }
        state.reserved += 1;
        Some(Reservation {
            queue: Arc::clone(self),
            committed: false,
        })
    }

    /// Queues a job that was already acknowledged (start-up recovery), ignoring capacity.
    pub fn push_recovered(&self, id: Uuid) {
        self.lock().waiting.push_back(id);
        self.wake.notify_one();
    }

    /// Takes the oldest waiting job, blocking until there is one; `None` once closed.
    pub fn pop(&self) -> Option<Uuid> {
        let mut state = self.lock();
        loop {
            if state.closed {
                return None;
            }
            if let Some(id) = state.waiting.pop_front() {
                return Some(id);
            }
            state = self.wake.wait(state).expect("job queue lock");
        }
    }

    /// Drops a waiting job (it was canceled); false when no worker was waiting for it.
    pub fn remove(&self, id: Uuid) -> bool {
        let mut state = self.lock();
        let before = state.waiting.len();
        state.waiting.retain(|queued| *queued != id);
        before != state.waiting.len()
    }

    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Stops handing out jobs and refuses reservations; waiting jobs stay stored as queued.
    pub fn close(&self) {
        self.lock().closed = true;
        self.wake.notify_all();
    }
}

impl Reservation {
    /// Turns the held slot into the waiting job `id`.
    pub fn commit(mut self, id: Uuid) {
        self.committed = true;
        let mut state = self.queue.lock();
        state.reserved -= 1;
        // After close the job stays queued in the database and runs on the next start.
        if !state.closed {
            state.waiting.push_back(id);
        }
        drop(state);
        self.queue.wake.notify_one();
    }
}

impl Drop for Reservation {
    fn drop(&mut self) {
        if !self.committed {
            self.queue.lock().reserved -= 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reservations_count_against_capacity_until_dropped() {
        let queue = JobQueue::new(2);
        let first = queue.try_reserve().unwrap();
        let second = queue.try_reserve().unwrap();
        assert!(queue.is_full());
        assert!(queue.try_reserve().is_none());
        drop(second);
        assert!(!queue.is_full());
        let id = Uuid::now_v7();
        first.commit(id);
        assert_eq!(queue.depth(), 1);
        assert_eq!(queue.pop(), Some(id));
    }

    #[test]
    fn recovered_jobs_ignore_capacity_and_keep_their_order() {
        let queue = JobQueue::new(1);
        let ids: Vec<Uuid> = (0..3).map(|_| Uuid::now_v7()).collect();
        for id in &ids {
            queue.push_recovered(*id);
        }
        assert!(queue.try_reserve().is_none());
        assert!(queue.remove(ids[1]));
        assert_eq!(queue.pop(), Some(ids[0]));
        assert_eq!(queue.pop(), Some(ids[2]));
    }

    #[test]
    fn close_wakes_waiting_workers() {
        let queue = JobQueue::new(1);
        let waiter = {
            let queue = Arc::clone(&queue);
            std::thread::spawn(move || queue.pop())
        };
        std::thread::sleep(std::time::Duration::from_millis(20));
        queue.close();
        assert_eq!(waiter.join().unwrap(), None);
    }
}
