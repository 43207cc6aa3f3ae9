//! The event stream's source: every event numbered (its SSE `id:`) and the last few kept, so
//! that a client that reconnects with `Last-Event-ID` is sent what it missed.

use super::LiveEvent;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use tokio::sync::broadcast;

/// Events kept for resuming streams: at a walk's 8-12 events a second, about two minutes.
pub const RECENT_EVENTS: usize = 1024;

/// One event as the stream sends it: its number and its JSON, serialised once.
#[derive(Debug, Clone, PartialEq)]
pub struct Numbered {
    pub id: u64,
    pub data: Arc<str>,
}

#[derive(Default)]
struct Recent {
    next_id: u64,
    kept: VecDeque<Numbered>,
}

/// The loop sends into it; each stream subscribes to it.
#[derive(Clone)]
pub struct EventLog {
    tx: broadcast::Sender<Numbered>,
    recent: Arc<Mutex<Recent>>,
}

impl Default for EventLog {
    fn default() -> Self {
        Self::new()
    }
}

impl EventLog {
    pub fn new() -> Self {
        Self {
            tx: broadcast::channel(RECENT_EVENTS).0,
            recent: Arc::default(),
        }
    }

    /// Number, keep and broadcast an event (no subscriber is fine).
    pub fn send(&self, e: &LiveEvent) {
        let data: Arc<str> = serde_json::to_string(e).expect("serialises").into();
        // Under the lock, so that ids reach the broadcast in the order they are kept.
        let mut r = self.recent.lock().expect("not poisoned");
        let n = Numbered {
            id: r.next_id,
            data,
        };
        r.next_id += 1;
        if r.kept.len() == RECENT_EVENTS {
            r.kept.pop_front();
        }
        r.kept.push_back(n.clone());
        let _ = self.tx.send(n);
    }

    /// A subscription, and the kept events after `last_id` (none without one): together
    /// every event after it exactly once, as long as it is still kept.
    pub fn subscribe_after(
        &self,
        last_id: Option<u64>,
    ) -> (Vec<Numbered>, broadcast::Receiver<Numbered>) {
        let r = self.recent.lock().expect("not poisoned");
        let rx = self.tx.subscribe();
        let missed = last_id.map_or_else(Vec::new, |k| {
            r.kept.iter().filter(|n| n.id > k).cloned().collect()
        });
        (missed, rx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(t: f64) -> LiveEvent {
        LiveEvent::Sim(felis_sim::Event::TouchDown {
            leg: felis_sim::Leg::Left,
            t,
            toe_rel_x: 0.0,
        })
    }

    /// A client that reconnects after event k gets k+1.. from the log and the rest live,
    /// each once; past the log's length only what is kept.
    #[test]
    fn a_resumed_subscription_misses_and_repeats_nothing() {
        let log = EventLog::new();
        for k in 0..5 {
            log.send(&event(k as f64));
        }
        let (missed, mut rx) = log.subscribe_after(Some(2));
        assert_eq!(missed.iter().map(|n| n.id).collect::<Vec<_>>(), [3, 4]);
        log.send(&event(5.0));
        assert_eq!(rx.try_recv().unwrap().id, 5);
        assert!(rx.try_recv().is_err());
        let (none, _) = log.subscribe_after(None);
        assert!(none.is_empty(), "a new client starts now");
        for k in 6..(RECENT_EVENTS as u64 + 10) {
            log.send(&event(k as f64));
        }
        let (missed, _) = log.subscribe_after(Some(0));
        assert_eq!(missed.len(), RECENT_EVENTS);
        assert_eq!(missed[0].id, 10);
    }
}
