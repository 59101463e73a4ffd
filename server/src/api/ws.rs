//! `/ws`: one websocket per viewer, carrying the video (binary), the state at 20 Hz, events
//! and command answers (text), and the viewer's commands.
//!
//! Video fan-out: the camera thread encodes each frame once and puts the finished message
//! (16-byte header + JPEG) into a watch channel. Every connection waits on that channel and
//! sends whatever is newest when it is ready, so a slow viewer skips frames instead of
//! queueing them, and never slows the others. A viewer that stops answering pings, or stops
//! reading so that a send cannot complete, is dropped.
//!
//! "Newest when it is ready" alone still lets the socket's buffers fill: a page whose main
//! thread is busy (software WebGL, a slow laptop) reads late, the kernel holds seconds of
//! video, and the state and command answers queue behind it. A viewer that acknowledges the
//! frames it has shown (`{"type":"frame_ack","seq"}`, as the page does) therefore has at most
//! [`VIDEO_WINDOW`] frames unacknowledged; the others are skipped. A viewer that never
//! acknowledges is sent frames as fast as it reads them, as before.

use super::access::{self, Access, HolderInfo, Owner, Presenter, Role};
use super::edges::{origin_allowed, ViewerSlot};
use super::wire::{self, ServerMessage};
use super::{check_limit_setpoints, ApiError, AppState, ErrorCode};
use crate::events::Level;
use axum::body::Bytes;
use axum::extract::ws::{close_code, CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::http::HeaderMap;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// How often the state goes out, and how long a viewer may stay silent to pings.
const STATE_PERIOD: Duration = Duration::from_millis(50);
const PING_PERIOD: Duration = Duration::from_secs(5);
const PONG_TIMEOUT: Duration = Duration::from_secs(15);
/// A send that has not completed in this long means a viewer that stopped reading: drop it.
const SEND_TIMEOUT: Duration = Duration::from_secs(5);

/// The frames an acknowledging viewer may have unacknowledged.
pub const VIDEO_WINDOW: usize = 2;

/// Which frames are in flight to one viewer, and whether one waits for the window to open.
#[derive(Debug, Default)]
struct VideoWindow {
    /// The sequence numbers sent and not yet acknowledged, oldest first.
    in_flight: std::collections::VecDeque<u64>,
    /// Whether the viewer acknowledges frames: until its first `frame_ack`, it is not limited.
    acknowledges: bool,
    /// A newer frame arrived while the window was closed.
    held: bool,
}

impl VideoWindow {
    fn open(&self) -> bool {
        !self.acknowledges || self.in_flight.len() < VIDEO_WINDOW
    }

    fn sent(&mut self, seq: u64) {
        self.in_flight.push_back(seq);
        // Unlimited viewers keep only the recent ones, for when they start acknowledging.
        while self.in_flight.len() > 8 * VIDEO_WINDOW {
            self.in_flight.pop_front();
        }
    }

    /// The viewer has shown `seq`: it and every frame before it are no longer in flight.
    fn ack(&mut self, seq: u64) {
        self.acknowledges = true;
        while self.in_flight.front().is_some_and(|&s| s <= seq) {
            self.in_flight.pop_front();
        }
    }
}

/// Sends one message; false when the viewer is gone or has stopped reading.
async fn send(socket: &mut WebSocket, message: Message) -> bool {
    matches!(
        tokio::time::timeout(SEND_TIMEOUT, socket.send(message)).await,
        Ok(Ok(()))
    )
}

// The video message's format is the camera's (it builds each message once, for every viewer).
pub use crate::camera::{frame_message, parse_frame_message, FRAME_HEADER_BYTES};

/// A command from a viewer. (The bodiless commands are empty struct variants so that serde
/// refuses unknown fields on them too.)
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMessage {
    Target {
        u: f64,
        v: f64,
    },
    ClearTarget {},
    /// A jog, as `POST /api/jog`.
    Jog {
        direction: [f64; 2],
        #[serde(default)]
        for_s: Option<f64>,
    },
    Setpoints {
        backbone_pa: Option<f64>,
        spam_pa: Option<[f64; 3]>,
    },
    Gripper {
        vacuum: bool,
        #[serde(default)]
        load_kg: Option<f64>,
    },
    Estop {},
    /// Take the control lease for this connection (or renew it). With `renew`, only renew it:
    /// a connection that no longer holds it (it lapsed, or was taken) is told so, and takes
    /// nothing (the page's renewals, which must not take back a lease its operator left).
    TakeControl {
        client: String,
        #[serde(default)]
        force: bool,
        #[serde(default)]
        renew: bool,
    },
    ReleaseControl {},
    /// The page measures its round trip with these; the answer is `{"type":"pong","id"}`.
    Ping {
        id: u64,
    },
    /// The viewer has shown this frame (see the module's note on video flow control).
    FrameAck {
        seq: u64,
    },
}

impl ClientMessage {
    /// What the message needs: reading, e-stop, the operator token, or a command's lease.
    fn access(&self) -> Access {
        match self {
            Self::Ping { .. } | Self::FrameAck { .. } => Access::Read,
            Self::Estop {} => Access::Estop,
            Self::TakeControl { .. } | Self::ReleaseControl {} => Access::Operator,
            Self::Target { .. }
            | Self::ClearTarget {}
            | Self::Jog { .. }
            | Self::Setpoints { .. }
            | Self::Gripper { .. } => Access::Command,
        }
    }
}

#[derive(Debug, Deserialize)]
pub struct WsQuery {
    token: Option<String>,
}

/// One websocket connection: its number (the lease's owner when it holds control) and role.
#[derive(Debug, Clone, Copy)]
pub struct Connection {
    pub id: u64,
    pub role: Role,
}

static NEXT_CONNECTION: AtomicU64 = AtomicU64::new(1);

pub async fn upgrade(
    State(app): State<AppState>,
    Query(query): Query<WsQuery>,
    headers: HeaderMap,
    connection: Option<axum::Extension<std::sync::Arc<super::connections::Connection>>>,
    ws: WebSocketUpgrade,
) -> Response {
    // A token (in the query or the header) when one is given; else the page's session cookie,
    // which only the console's own page may use.
    let given = query
        .token
        .or_else(|| super::access::bearer(&headers).map(str::to_string));
    let Some((role, by_cookie)) = super::access::credentials(&app, given.as_deref(), &headers) else {
        return ApiError::new(
            ErrorCode::Unauthorized,
            "missing or wrong token (use /ws?token=..., or log in with the URL serve printed)",
        )
        .into_response();
    };
    if let Some(axum::Extension(c)) = &connection {
        c.authenticated();
    }
    let origin_ok = if by_cookie {
        super::access::session::same_origin(&headers, &app.edges.allowed_origins)
    } else {
        origin_allowed(&headers, &app.edges.allowed_origins)
    };
    if !origin_ok {
        return ApiError::new(
            ErrorCode::BadOrigin,
            "the Origin header does not match the host (server.allowed_origins adds others)",
        )
        .into_response();
    }
    // Viewer tokens share server.max_viewers; one place more is kept for the operator, so that
    // viewers who fill the rest never shut out the one who can stop the robot.
    let places = match role {
        Role::Viewer => app.edges.max_viewers,
        Role::Operator => app.edges.max_viewers + 1,
    };
    let Some(slot) = ViewerSlot::take(&app.clients, places) else {
        return ApiError::new(
            ErrorCode::TooManyViewers,
            format!(
                "{} viewers are connected, the most server.max_viewers allows",
                app.edges.max_viewers
            ),
        )
        .into_response();
    };
    let connection = Connection {
        id: NEXT_CONNECTION.fetch_add(1, Ordering::Relaxed),
        role,
    };
    // Messages up to 4x the cap are read and refused with 1009 here; larger ones fail in the
    // websocket layer without being buffered whole.
    let hard = app.edges.max_ws_message_bytes.saturating_mul(4).max(1024);
    ws.max_message_size(hard)
        .max_frame_size(hard)
        .on_upgrade(move |socket| viewer(socket, app, connection, slot))
}

/// The `control` message: the holder, and whether it is this connection (then also how long
/// the lease lasts without a renewal, for the page that renews it while it is used).
fn control_message(
    app: &AppState,
    holder: Option<&HolderInfo>,
    connection: Connection,
    lease: Option<&str>,
) -> ServerMessage {
    let yours = holder.is_some_and(|h| h.owner == Owner::Socket(connection.id));
    ServerMessage::Control(wire::Control {
        holder: holder.map(wire::Holder::from),
        yours,
        lease_timeout_s: yours.then(|| app.lease.timeout_s()),
        // For the page's REST calls (reset, calibrate) in X-Softarm-Lease.
        lease: lease.filter(|_| yours).map(str::to_string),
    })
}

/// The close frame for a message over the cap.
fn too_big(max: usize) -> Message {
    Message::Close(Some(CloseFrame {
        code: close_code::SIZE,
        reason: format!("messages are limited to {max} bytes (server.max_ws_message_bytes)").into(),
    }))
}

/// Runs one viewer's connection until it closes, fails or stops answering.
async fn viewer(mut socket: WebSocket, app: AppState, connection: Connection, slot: ViewerSlot) {
    let mut frames = app.camera.subscribe();
    let mut events = app.events.subscribe();
    let mut control = app.lease.subscribe();
    let mut state_tick = tokio::time::interval(STATE_PERIOD);
    state_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut ping_tick = tokio::time::interval(PING_PERIOD);
    let mut last_pong = tokio::time::Instant::now();
    let max_message = app.edges.max_ws_message_bytes;
    let mut window = VideoWindow::default();
    let hello = ServerMessage::Hello(wire::Hello {
        limits: wire::Limits {
            backbone_pa: app.model.max_backbone_pa(),
            spam_pa: app.model.max_spam_pa(),
        },
        camera: wire::CameraSize {
            width: app.camera.width,
            height: app.camera.height,
        },
        arm: wire::ArmGeometry {
            spam_offset_m: app.model.spam_offset_m(),
            spam_angles_rad: app.model.config.spam.angles_rad,
            backbone_diameter_m: app.model.config.backbone.diameter_m,
            spam_diameter_m: 2.0 * app.model.config.spam.flat_width_m / std::f64::consts::PI,
        },
        backend: app.backend.to_string(),
        role: match connection.role {
            Role::Operator => "operator",
            Role::Viewer => "viewer",
        }
        .to_string(),
    });
    let mut alive = send(&mut socket, Message::Text(hello.text().into())).await;
    let first = control_message(&app, control.borrow_and_update().as_ref(), connection, None);
    alive = alive && send(&mut socket, Message::Text(first.text().into())).await;
    while alive {
        tokio::select! {
            changed = frames.changed() => {
                if changed.is_err() {
                    break;
                }
                let frame = frames.borrow_and_update().clone();
                if !window.open() {
                    window.held = true;
                } else if let Some(frame) = frame {
                    alive = send_frame(&mut socket, &app, &mut window, frame).await;
                }
            }
            changed = control.changed() => {
                if changed.is_err() {
                    break;
                }
                let m = control_message(&app, control.borrow_and_update().as_ref(), connection, None);
                alive = send(&mut socket, Message::Text(m.text().into())).await;
            }
            _ = state_tick.tick() => {
                if let Some(s) = app.shared.state.load() {
                    let m = ServerMessage::State(Box::new(super::state(&s, &app)));
                    alive = send(&mut socket, Message::Text(m.text().into())).await;
                }
            }
            _ = ping_tick.tick() => {
                if last_pong.elapsed() > PONG_TIMEOUT {
                    tracing::info!("dropping a viewer that stopped answering pings");
                    break;
                }
                alive = send(&mut socket, Message::Ping(Bytes::from_static(b"softarm"))).await;
            }
            event = events.recv() => {
                match event {
                    Ok(e) => alive = send(&mut socket, Message::Text(e.into())).await,
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
                }
            }
            incoming = socket.recv() => {
                match incoming {
                    Some(Ok(Message::Text(text))) if text.len() > max_message => {
                        let _ = send(&mut socket, too_big(max_message)).await;
                        break;
                    }
                    Some(Ok(Message::Text(text))) => match parse(text.as_str()) {
                        Ok(ClientMessage::FrameAck { seq }) => {
                            window.ack(seq);
                            let newest = frames.borrow_and_update().clone();
                            if let (true, true, Some(frame)) = (window.held, window.open(), newest) {
                                window.held = false;
                                alive = send_frame(&mut socket, &app, &mut window, frame).await;
                            }
                        }
                        parsed => {
                            if let Some(answer) = parsed.map_or_else(Some, |m| handle_message(&app, connection, m)) {
                                alive = send(&mut socket, Message::Text(answer.text().into())).await;
                            }
                        }
                    },
                    // A pong keeps the connection, not the lease (a page left open in a hidden
                    // tab answers them too).
                    Some(Ok(Message::Pong(_))) => last_pong = tokio::time::Instant::now(),
                    Some(Ok(Message::Binary(b))) if b.len() > max_message => {
                        let _ = send(&mut socket, too_big(max_message)).await;
                        break;
                    }
                    Some(Ok(Message::Binary(_))) => {
                        let answer = ServerMessage::Error {
                            code: "binary_not_accepted",
                            message: "commands are JSON text messages".into(),
                        };
                        alive = send(&mut socket, Message::Text(answer.text().into())).await;
                    }
                    Some(Ok(Message::Ping(_))) => {}
                    Some(Err(e)) if is_message_too_long(&e) => {
                        let _ = send(&mut socket, too_big(max_message)).await;
                        break;
                    }
                    Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                }
            }
        }
    }
    if let Some(change) = app.lease.socket_closed(connection.id) {
        app.event(Level::Info, change);
    }
    drop(slot);
}

/// Sends one video frame and counts it in flight; false when the viewer is gone.
async fn send_frame(
    socket: &mut WebSocket,
    app: &AppState,
    window: &mut VideoWindow,
    frame: crate::camera::VideoFrame,
) -> bool {
    let seq = frame.seq;
    let alive = send(socket, Message::Binary(frame.message)).await;
    if alive {
        window.sent(seq);
        app.video_latency_us
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .record(frame.captured.elapsed().as_secs_f64() * 1e6);
    }
    alive
}

/// Whether the websocket read failed on `server.max_ws_message_bytes`. axum's error is opaque
/// (it boxes tungstenite's, of a version axum picks, so a downcast to ours would never match), so
/// this reads its message: tungstenite's `CapacityError::MessageTooLong` says "Message too long",
/// and a frame over the limit says "limit". `tests/access.rs` sends such a message and expects
/// the close with 1009: it fails if the dependency's message changes.
fn is_message_too_long(e: &axum::Error) -> bool {
    let text = e.to_string();
    text.contains("too long") || text.contains("limit")
}

/// The `error` message for a refused command.
fn error_message(e: &ApiError) -> ServerMessage {
    ServerMessage::Error {
        code: e.code.as_str(),
        message: e.message.clone(),
    }
}

/// Reads one text message as a command; the `error` message when it is not one.
fn parse(text: &str) -> Result<ClientMessage, ServerMessage> {
    serde_json::from_str(text).map_err(|e| {
        let code = if e.is_syntax() || e.is_eof() {
            ErrorCode::BadJson
        } else {
            ErrorCode::InvalidMessage
        };
        error_message(&ApiError::new(code, e.to_string()))
    })
}

/// Carries out one text command; the answer, if any, goes back to this viewer only.
pub fn handle_text(app: &AppState, connection: Connection, text: &str) -> Option<ServerMessage> {
    parse(text).map_or_else(Some, |m| handle_message(app, connection, m))
}

/// Carries out one command.
fn handle_message(app: &AppState, connection: Connection, message: ClientMessage) -> Option<ServerMessage> {
    let error = |e: ApiError| Some(error_message(&e));
    let by = Presenter {
        lease: None,
        socket: Some(connection.id),
    };
    // A read (a ping, a frame's acknowledgement) keeps the connection, not the lease: only
    // commands and `take_control` renew it.
    let needs = message.access();
    let checked_by = if needs == Access::Read {
        Presenter::default()
    } else {
        by
    };
    let _in_flight = match access::check(app, connection.role, needs, checked_by) {
        Ok(guard) => guard,
        Err(e) => return error(e),
    };
    let result = match message {
        ClientMessage::Target { u, v } => {
            super::servo::set_target(app, u, v).map(|id| Some(ServerMessage::Target { target_id: id }))
        }
        ClientMessage::Jog { direction, for_s } => super::servo::jog(app, direction, for_s).map(|_| None),
        ClientMessage::ClearTarget {} => {
            super::clear_target(app);
            Ok(None)
        }
        ClientMessage::Setpoints { backbone_pa, spam_pa } => {
            check_limit_setpoints(app, backbone_pa, spam_pa).map(|()| {
                super::apply_setpoints(app, backbone_pa, spam_pa);
                None
            })
        }
        ClientMessage::Gripper { vacuum, load_kg } => super::set_gripper(app, vacuum, load_kg).map(|()| None),
        ClientMessage::Estop {} => {
            super::estop(app);
            Ok(None)
        }
        ClientMessage::TakeControl { renew: true, .. } => {
            if let Some(change) = app.lease.renew(by) {
                app.event(Level::Info, change);
            }
            Ok(Some(control_message(
                app,
                app.lease.holder().0.as_ref(),
                connection,
                None,
            )))
        }
        ClientMessage::TakeControl { client, force, .. } => super::control::check_client(&client)
            .and_then(|client| {
                app.lease
                    .take(
                        client,
                        force,
                        by,
                        Owner::Socket(connection.id),
                        super::control::now_s(app),
                    )
                    .map_err(ApiError::from)
            })
            .map(|(lease, change)| {
                if let Some(change) = change {
                    app.event(Level::Info, change);
                }
                Some(control_message(
                    app,
                    app.lease.holder().0.as_ref(),
                    connection,
                    Some(&lease),
                ))
            }),
        ClientMessage::ReleaseControl {} => app.lease.release(by).map_err(ApiError::from).map(|change| {
            if let Some(change) = change {
                app.event(Level::Info, change);
            }
            Some(control_message(app, app.lease.holder().0.as_ref(), connection, None))
        }),
        ClientMessage::Ping { id } => Ok(Some(ServerMessage::Pong { id })),
        // Acknowledgements are the connection's own business (its video window).
        ClientMessage::FrameAck { .. } => Ok(None),
    };
    match result {
        Ok(answer) => answer,
        Err(e) => error(e),
    }
}
