//! The queue's admission check and the workers' wake-up call. The queue itself is the job
//! store (its queued rows, shared by every process); this process adds the uploads it is
//! still receiving, so the queue stays bounded while bodies arrive.
//!
//! An upload first reserves a slot (before the slow body, probe and storage work), counted
//! against the jobs queued in the store plus this process's other reservations; the store
//! checks the capacity again, atomically, when it inserts the job.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

pub struct JobQueue {
    capacity: usize,
    state: Mutex<QueueState>,
    wake: Condvar,
}

struct QueueState {
    reserved: usize,
    /// Bumped by every stored job, so a worker that looked at the store just before it knows
    /// to look again.
    stored: u64,
    closed: bool,
}

/// A held queue slot; dropping it gives the slot back.
pub struct Reservation {
    queue: Arc<JobQueue>,
}

impl JobQueue {
    pub fn new(capacity: usize) -> Arc<Self> {
        Arc::new(Self {
            capacity,
            state: Mutex::new(QueueState {
                reserved: 0,
                stored: 0,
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

    /// Holds a slot for an upload being received, with `waiting` jobs queued in the store;
    /// `None` when the queue is full or closed.
    pub fn try_reserve(self: &Arc<Self>, waiting: usize) -> Option<Reservation> {
        let mut state = self.lock();
        if state.closed || waiting + state.reserved >= self.capacity {
            return None;
        }
        state.reserved += 1;
        Some(Reservation {
            queue: Arc::clone(self),
        })
    }

    /// Where the store's queue stands, for [`JobQueue::wait_for_work`].
    pub fn mark(&self) -> u64 {
        self.lock().stored
    }

    /// Waits until a job is stored after `mark` or `poll` passes (jobs stored by other
    /// processes, or put back by the lease check, are found by the poll); false once closed.
    pub fn wait_for_work(&self, mark: u64, poll: Duration) -> bool {
        let state = self.lock();
        let (state, _) = self
            .wake
            .wait_timeout_while(state, poll, |state| !state.closed && state.stored == mark)
            .expect("job queue lock");
        !state.closed
    }

    /// A job was stored (or put back): wakes a waiting worker.
    pub fn notify_stored(&self) {
        self.lock().stored += 1;
        self.wake.notify_one();
    }

    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Stops handing out work and refuses reservations; waiting jobs stay stored as queued.
    pub fn close(&self) {
        self.lock().closed = true;
        self.wake.notify_all();
    }
}

impl Drop for Reservation {
    fn drop(&mut self) {
        self.queue.lock().reserved -= 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reservations_and_stored_jobs_count_against_capacity() {
        let queue = JobQueue::new(3);
        let first = queue.try_reserve(1).unwrap();
        let second = queue.try_reserve(1).unwrap();
        assert!(queue.try_reserve(1).is_none());
        assert!(queue.try_reserve(0).is_some());
        drop(second);
        assert!(queue.try_reserve(1).is_some());
        drop(first);
        assert!(queue.try_reserve(3).is_none());
    }

    #[test]
    fn a_stored_job_wakes_a_waiting_worker_and_close_wakes_them_all() {
        let queue = JobQueue::new(1);
        let mark = queue.mark();
        let waiter = {
            let queue = Arc::clone(&queue);
            std::thread::spawn(move || queue.wait_for_work(mark, Duration::from_secs(60)))
        };
        std::thread::sleep(Duration::from_millis(20));
        queue.notify_stored();
        assert!(
            waiter.join().unwrap(),
            "woken by the stored job, not closed"
        );
        // Stored since the mark: no wait at all.
        assert!(queue.wait_for_work(mark, Duration::from_secs(60)));

        let mark = queue.mark();
        let waiter = {
            let queue = Arc::clone(&queue);
            std::thread::spawn(move || queue.wait_for_work(mark, Duration::from_secs(60)))
        };
        std::thread::sleep(Duration::from_millis(20));
        queue.close();
        assert!(!waiter.join().unwrap());
        assert!(queue.try_reserve(0).is_none());
    }
}
