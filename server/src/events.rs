//! One event path (#30): what the console tells whoever watches it goes to every viewer (the
//! websocket's `{"type": "event", "level", "message"}`), to the recording (its `events` log,
//! stamped on the loop's clock) and to the log (`tracing`, at the event's own level). The API,
//! the servo thread and the sweeper each hold a clone of one [`Events`].

use crate::control::LoopHandle;
use crate::record::RecorderInputs;
use std::sync::Arc;
use tokio::sync::broadcast;

/// How much an event matters: the contract's `level`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Info,
    /// An operator's note, kept in the recording.
    Note,
    Warn,
    Error,
}

impl Level {
    /// As the wire and the recording write it.
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Info => "INFO",
            Level::Note => "NOTE",
            Level::Warn => "WARN",
            Level::Error => "ERROR",
        }
    }
}

/// The websocket's `event` message: `{"type": "event", level, message}`.
#[derive(Debug, serde::Serialize)]
struct EventMessage<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    level: &'static str,
    message: &'a str,
}

/// The websocket's event message, as text.
pub fn event_message(level: Level, message: &str) -> String {
    let m = EventMessage {
        kind: "event",
        level: level.as_str(),
        message,
    };
    // Two strings always serialize.
    serde_json::to_string(&m).unwrap_or_default()
}

/// Where events go; clone it for each thread.
#[derive(Debug, Clone)]
pub struct Events {
    viewers: broadcast::Sender<String>,
    recorder: Option<RecorderInputs>,
    /// The loop's state, for the recording's time stamp.
    shared: Arc<LoopHandle>,
}

impl Events {
    pub fn new(viewers: broadcast::Sender<String>, recorder: Option<RecorderInputs>, shared: Arc<LoopHandle>) -> Self {
        Self {
            viewers,
            recorder,
            shared,
        }
    }

    /// Tells the viewers, the recording and the log.
    pub fn send(&self, level: Level, message: impl Into<String>) {
        let message = message.into();
        match level {
            Level::Info | Level::Note => tracing::info!("{message}"),
            Level::Warn => tracing::warn!("{message}"),
            Level::Error => tracing::error!("{message}"),
        }
        if let Some(r) = &self.recorder {
            r.event(
                self.shared.state.load().map_or(0.0, |s| s.time_s),
                level.as_str(),
                message.clone(),
            );
        }
        let _ = self.viewers.send(event_message(level, &message));
    }

    /// Tells the viewers alone: for what the recording cannot take (it has stopped) and the
    /// log has already said.
    pub fn to_viewers(&self, level: Level, message: &str) {
        let _ = self.viewers.send(event_message(level, message));
    }

    /// A new viewer's feed of events (and of whatever else is broadcast to the pages).
    pub fn subscribe(&self) -> broadcast::Receiver<String> {
        self.viewers.subscribe()
    }
}
