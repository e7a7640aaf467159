//! A bounded queue that, when full, drops its oldest item to take a new one: between the bridge's
//! iceoryx2 side (which must never wait) and its network side (which may), and between Zenoh's
//! delivery and a remote monitor's view. What cannot be taken in time is lost oldest-first;
//! nothing is ever queued without bound.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};

/// The queue; shared by reference (`Arc`) between one producer and one consumer thread.
pub struct DropOldest<T> {
    state: Mutex<State<T>>,
    ready: Condvar,
    capacity: usize,
}

struct State<T> {
    items: VecDeque<T>,
    dropped: u64,
    closed: bool,
}

impl<T> DropOldest<T> {
    /// A queue holding at most `capacity` items (at least one).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        DropOldest {
            state: Mutex::new(State {
                items: VecDeque::with_capacity(capacity),
                dropped: 0,
                closed: false,
            }),
            ready: Condvar::new(),
            capacity,
        }
    }

    fn lock(&self) -> MutexGuard<'_, State<T>> {
        // A panicking consumer leaves the queue's data intact: go on with it.
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Adds `item`, dropping the oldest one when full. Never blocks for long (one lock).
    pub fn push(&self, item: T) {
        let mut state = self.lock();
        if state.items.len() == self.capacity {
            state.items.pop_front();
            state.dropped += 1;
        }
        state.items.push_back(item);
        drop(state);
        self.ready.notify_one();
    }

    /// Takes the oldest item, waiting until there is one; None once the queue is closed and
    /// empty. The rest stay queued (and droppable) meanwhile.
    pub fn next(&self) -> Option<T> {
        let mut state = self.lock();
        while state.items.is_empty() && !state.closed {
            state = self
                .ready
                .wait(state)
                .unwrap_or_else(|poisoned| poisoned.into_inner());
        }
        state.items.pop_front()
    }

    /// Takes everything queued, oldest first, without waiting (empty when nothing is).
    pub fn take_ready(&self) -> Vec<T> {
        self.lock().items.drain(..).collect()
    }

    /// No more items will come: the consumer drains what is left, then gets None.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// Items waiting.
    pub fn len(&self) -> usize {
        self.lock().items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Items dropped so far to make room.
    pub fn dropped(&self) -> u64 {
        self.lock().dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_full_queue_drops_the_oldest() {
        let queue = DropOldest::new(3);
        for i in 0..5 {
            queue.push(i);
        }
        assert_eq!((queue.dropped(), queue.len()), (2, 3));
        assert_eq!(queue.next(), Some(2));
        assert_eq!(queue.take_ready(), vec![3, 4]);
        assert!(queue.is_empty() && queue.take_ready().is_empty());
        queue.push(9);
        queue.close();
        assert_eq!(queue.next(), Some(9), "what is left is still delivered");
        assert_eq!(queue.next(), None);
    }

    #[test]
    fn a_waiting_consumer_is_woken_by_a_push_and_by_close() {
        let queue = Arc::new(DropOldest::new(8));
        let consumer = {
            let queue = queue.clone();
            std::thread::spawn(move || {
                let mut got = Vec::new();
                while let Some(item) = queue.next() {
                    got.push(item);
                }
                got
            })
        };
        for i in 0..100 {
            queue.push(i);
        }
        queue.close();
        let got = consumer.join().unwrap();
        // Whatever was dropped, what arrives is in order and ends with the newest.
        assert!(got.windows(2).all(|w| w[0] < w[1]), "{got:?}");
        assert_eq!(got.last(), Some(&99));
        assert_eq!(got.len() as u64 + queue.dropped(), 100);
    }
}
