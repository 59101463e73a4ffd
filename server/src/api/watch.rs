//! Waiting for the robot without polling. The loop's state and its reset answers reach the
//! async side as a tokio watch channel; the servo's status is one too (see
//! [`crate::servo::service::ServoHandle::watch_status`]).
//!
//! The loop never touches the channel (a watch takes a lock, and a cycle takes none shared with
//! async code): one pump task copies the loop's seqlocks into it once per loop period, and only
//! when a new cycle or a new reset answer has been published. Every handler that waits for the
//! loop (e-stop, reset, `DELETE /api/target`) awaits a change of the channel, bounded in time.

use crate::control::{ControlState, LoopHandle, ResetOutcome};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;

/// What the loop last published.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopNews {
    /// None until the loop's first cycle.
    pub state: Option<ControlState>,
    /// The last answered reset request, and its outcome.
    pub reset: (u64, ResetOutcome),
}

/// The loop's news as a watch channel; cheap to clone.
#[derive(Debug, Clone)]
pub struct LoopWatch {
    news: Arc<watch::Sender<LoopNews>>,
    shared: Arc<LoopHandle>,
    period: Duration,
}

impl LoopWatch {
    /// For the loop that publishes into `shared` every `period_s`.
    pub fn new(shared: Arc<LoopHandle>, period_s: f64) -> Self {
        let first = LoopNews {
            state: shared.state.load(),
            reset: shared.reset_answer(),
        };
        Self {
            news: Arc::new(watch::channel(first).0),
            shared,
            period: softarm_hardware::rig::wait(period_s.max(1e-4)),
        }
    }

    /// Copies the loop's news into the channel, each loop period, for as long as it runs.
    pub async fn pump(self) {
        let mut tick = tokio::time::interval(self.period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            tick.tick().await;
            let news = LoopNews {
                state: self.shared.state.load(),
                reset: self.shared.reset_answer(),
            };
            self.news.send_if_modified(|old| {
                let fresh = old.state.map(|s| s.cycles) != news.state.map(|s| s.cycles) || old.reset != news.reset;
                if fresh {
                    *old = news;
                }
                fresh
            });
        }
    }

    /// The first published state for which `done` holds (the current one included), or None
    /// after `timeout`.
    #[allow(clippy::let_and_return)] // see the binding at its end
    pub async fn state_where(&self, timeout: Duration, done: impl Fn(&ControlState) -> bool) -> Option<ControlState> {
        let mut rx = self.news.subscribe();
        let found = tokio::time::timeout(timeout, rx.wait_for(|n| n.state.as_ref().is_some_and(&done))).await;
        // Bound, not returned at once: the borrow of `rx` in `found` must end before `rx` is
        // dropped at the end of the block.
        let state = found.ok()?.ok()?.state;
        state
    }

    /// The loop's answer to reset request `id`, or None after `timeout`.
    pub async fn reset_answer(&self, id: u64, timeout: Duration) -> Option<ResetOutcome> {
        let mut rx = self.news.subscribe();
        let found = tokio::time::timeout(
            timeout,
            rx.wait_for(|n| n.reset.0 >= id && n.reset.1 != ResetOutcome::Pending),
        )
        .await;
        let outcome = found.ok()?.ok()?.reset.1;
        Some(outcome)
    }
}
