//! The bounded queue between a camera and the pipeline: when the pipeline falls behind a live camera the
//! oldest frames are dropped (and counted); a replay that is not paced blocks instead, losing nothing.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, PoisonError};

/// A bounded queue of frames (or anything) between one producer and one consumer.
#[derive(Debug)]
pub struct FrameQueue<T> {
    state: Mutex<QueueState<T>>,
    changed: Condvar,
    capacity: usize,
    drop_oldest: bool,
}

#[derive(Debug)]
struct QueueState<T> {
    items: VecDeque<T>,
    closed: bool,
    dropped: u64,
}

impl<T> FrameQueue<T> {
    /// A queue of at most `capacity` items (at least one); `drop_oldest` drops the oldest when full (a live
    /// camera), otherwise the producer waits (a replay).
    pub fn new(capacity: usize, drop_oldest: bool) -> Self {
        Self {
            state: Mutex::new(QueueState { items: VecDeque::new(), closed: false, dropped: 0 }),
            changed: Condvar::new(),
            capacity: capacity.max(1),
            drop_oldest,
        }
    }

    /// Adds an item; false when the consumer has closed the queue.
    pub fn push(&self, item: T) -> bool {
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        while !self.drop_oldest && state.items.len() >= self.capacity && !state.closed {
            state = self.changed.wait(state).unwrap_or_else(PoisonError::into_inner);
        }
        if state.closed {
            return false;
        }
        if state.items.len() >= self.capacity {
            state.items.pop_front();
            state.dropped += 1;
        }
        state.items.push_back(item);
        drop(state);
        self.changed.notify_all();
        true
    }

    /// The oldest item, waiting for one; `None` once the queue is closed and empty.
    pub fn pop(&self) -> Option<T> {
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        loop {
            if let Some(item) = state.items.pop_front() {
                drop(state);
                self.changed.notify_all();
                return Some(item);
            }
            if state.closed {
                return None;
            }
            state = self.changed.wait(state).unwrap_or_else(PoisonError::into_inner);
        }
    }

    /// Ends the stream (either side): the producer's pushes fail, the consumer drains what is left.
    pub fn close(&self) {
        self.state.lock().unwrap_or_else(PoisonError::into_inner).closed = true;
        self.changed.notify_all();
    }

    /// Items dropped so far.
    pub fn dropped(&self) -> u64 {
        self.state.lock().unwrap_or_else(PoisonError::into_inner).dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_queue_drops_the_oldest_and_a_replay_blocks() {
        let q = FrameQueue::new(2, true);
        for i in 0..5 {
            assert!(q.push(i));
        }
        q.close();
        assert_eq!((q.pop(), q.pop(), q.pop(), q.dropped()), (Some(3), Some(4), None, 3));

        let q = FrameQueue::new(1, false);
        std::thread::scope(|s| {
            s.spawn(|| {
                for i in 0..100 {
                    q.push(i);
                }
                q.close();
            });
            let got: Vec<i32> = std::iter::from_fn(|| q.pop()).collect();
            assert_eq!(got, (0..100).collect::<Vec<_>>());
        });
        assert_eq!(q.dropped(), 0);
    }
}
