//! Who may command: the two roles and the control lease (CONTRACT.md "Control and roles").
//!
//! - **Roles.** The operator token commands; the viewer token only reads. The role is checked
//!   first (403 `forbidden`), then the lease (409 `control_held`).
//! - **The lease.** At most one client holds it: a REST client that presents its id in
//!   `X-Softarm-Lease`, or the websocket connection that took it. While it is held, every other
//!   client's commands are refused; with no holder every operator command is accepted.
//! - **Lapse.** The lease lapses after `server.lease_timeout_s` without a command or a renewal
//!   from its holder. A request in flight (a `wait_s`, a calibration) keeps it alive, and so does
//!   a websocket holder that answers its pings. It lapses at once when that websocket closes.
//!
//! E-stop is never refused to a valid token. `/api/sim/faults` needs the operator token but
//! ignores the lease, so that a test rig can inject faults while a script holds control.

use super::{ApiError, AppState};
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde_json::{json, Value};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The header a REST client presents its lease in.
pub const LEASE_HEADER: &str = "x-softarm-lease";

/// What a valid token may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Operator,
    Viewer,
}

/// The two tokens. Compared in constant time.
#[derive(Debug, Clone)]
pub struct Tokens {
    pub operator: std::sync::Arc<str>,
    pub viewer: Option<std::sync::Arc<str>>,
}

impl Tokens {
    /// The role of a presented token; None for a missing or wrong one.
    pub fn role(&self, given: Option<&str>) -> Option<Role> {
        let given = given?;
        // Both comparisons always run, so the time does not say which token was close.
        let operator = constant_time_eq(given.as_bytes(), self.operator.as_bytes());
        let viewer = self.viewer.as_ref().is_some_and(|v| constant_time_eq(given.as_bytes(), v.as_bytes()));
        if operator {
            Some(Role::Operator)
        } else if viewer {
            Some(Role::Viewer)
        } else {
            None
        }
    }
}

/// Equal-length inputs take the same time whatever their content.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Who holds a lease: a REST client (by its id alone) or one websocket connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Owner {
    Rest,
    Socket(u64),
}

/// The presenter of a command: the lease id it sent, and its websocket connection if any.
#[derive(Debug, Clone, Copy, Default)]
pub struct Presenter<'a> {
    pub lease: Option<&'a str>,
    pub socket: Option<u64>,
}

#[derive(Debug, Clone)]
struct Holder {
    id: String,
    client: String,
    owner: Owner,
    /// The control clock when it was taken, s.
    since_s: f64,
    last_seen: Instant,
    in_flight: usize,
}

impl Holder {
    fn is(&self, p: Presenter<'_>) -> bool {
        match self.owner {
            Owner::Socket(conn) if p.socket == Some(conn) => true,
            _ => p.lease.is_some_and(|l| constant_time_eq(l.as_bytes(), self.id.as_bytes())),
        }
    }
}

/// The public account of the holder: `null` or `{client, since_s}`.
pub fn holder_json(holder: Option<&HolderInfo>) -> Value {
    holder.map_or(Value::Null, |h| json!({"client": h.client, "since_s": h.since_s}))
}

/// What every client may know about the holder.
#[derive(Debug, Clone, PartialEq)]
pub struct HolderInfo {
    pub client: String,
    pub since_s: f64,
    pub owner: Owner,
}

/// A refused take: someone else holds the lease.
#[derive(Debug, Clone)]
pub struct Held(pub HolderInfo);

impl From<Held> for ApiError {
    fn from(Held(h): Held) -> Self {
        ApiError::new(StatusCode::CONFLICT, "control_held", format!("{} holds control (since {:.1} s); take it with force, or wait for it to be released", h.client, h.since_s))
    }
}

/// A change of holder, as the line for the events log.
pub type Change = String;

/// The control lease.
#[derive(Debug)]
pub struct Lease {
    holder: Mutex<Option<Holder>>,
    timeout: Duration,
    /// The holder as every client sees it; websockets watch it.
    changes: tokio::sync::watch::Sender<Option<HolderInfo>>,
}

impl Lease {
    pub fn new(timeout_s: f64) -> Self {
        Self { holder: Mutex::new(None), timeout: Duration::from_secs_f64(timeout_s), changes: tokio::sync::watch::channel(None).0 }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Option<Holder>> {
        self.holder.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub fn subscribe(&self) -> tokio::sync::watch::Receiver<Option<HolderInfo>> {
        self.changes.subscribe()
    }

    fn publish(&self, holder: Option<&Holder>) {
        let info = holder.map(|h| HolderInfo { client: h.client.clone(), since_s: h.since_s, owner: h.owner });
        self.changes.send_if_modified(|now| {
            let changed = *now != info;
            *now = info;
            changed
        });
    }

    /// Drops a holder that has been silent for longer than the timeout; says who lapsed.
    fn lapse(&self, slot: &mut Option<Holder>, now: Instant) -> Option<Change> {
        let lapsed = slot.as_ref().is_some_and(|h| h.in_flight == 0 && now.duration_since(h.last_seen) > self.timeout);
        if lapsed {
            let h = slot.take()?;
            self.publish(None);
            return Some(format!("control: {}'s lease lapsed after {:.0} s without a command", h.client, self.timeout.as_secs_f64()));
        }
        None
    }

    /// The holder now (after any lapse), and the lapse to log if one happened.
    pub fn holder(&self) -> (Option<HolderInfo>, Option<Change>) {
        let mut slot = self.lock();
        let change = self.lapse(&mut slot, Instant::now());
        (slot.as_ref().map(|h| HolderInfo { client: h.client.clone(), since_s: h.since_s, owner: h.owner }), change)
    }

    /// Takes the lease for `client`, or renews it for its holder. Another holder refuses,
    /// unless `force`. Answers the lease id and the change to log.
    pub fn take(&self, client: &str, force: bool, by: Presenter<'_>, owner: Owner, now_s: f64) -> Result<(String, Option<Change>), Held> {
        let mut slot = self.lock();
        let lapsed = self.lapse(&mut slot, Instant::now());
        if let Some(h) = slot.as_mut() {
            if h.is(by) {
                h.last_seen = Instant::now();
                return Ok((h.id.clone(), lapsed));
            }
            if !force {
                return Err(Held(HolderInfo { client: h.client.clone(), since_s: h.since_s, owner: h.owner }));
            }
        }
        let previous = slot.take();
        let id = new_lease_id();
        let holder = Holder { id: id.clone(), client: client.to_string(), owner, since_s: now_s, last_seen: Instant::now(), in_flight: 0 };
        self.publish(Some(&holder));
        *slot = Some(holder);
        let message = match previous {
            Some(p) => format!("control: {client} took control from {} (forced)", p.client),
            None => format!("control: {client} took control"),
        };
        Ok((id, Some(lapsed.map_or(message.clone(), |l| format!("{l}; {message}")))))
    }

    /// Gives the lease back: only its holder may. Answers the change to log, None when there
    /// was no holder (releasing nothing is not an error).
    pub fn release(&self, by: Presenter<'_>) -> Result<Option<Change>, Held> {
        let mut slot = self.lock();
        let lapsed = self.lapse(&mut slot, Instant::now());
        match slot.as_ref() {
            None => Ok(lapsed),
            Some(h) if h.is(by) => {
                let client = h.client.clone();
                *slot = None;
                self.publish(None);
                Ok(Some(format!("control: {client} released control")))
            }
            Some(h) => Err(Held(HolderInfo { client: h.client.clone(), since_s: h.since_s, owner: h.owner })),
        }
    }

    /// A websocket closed: its lease, if it held one, ends with it.
    pub fn socket_closed(&self, conn: u64) -> Option<Change> {
        let mut slot = self.lock();
        if slot.as_ref().is_some_and(|h| h.owner == Owner::Socket(conn)) {
            let h = slot.take()?;
            self.publish(None);
            return Some(format!("control: {}'s connection closed; control released", h.client));
        }
        None
    }

    /// A websocket holder answered a ping: it is still there.
    pub fn socket_alive(&self, conn: u64) {
        if let Some(h) = self.lock().as_mut().filter(|h| h.owner == Owner::Socket(conn)) {
            h.last_seen = Instant::now();
        }
    }

    /// Lets a command through when nobody holds the lease or its presenter does (renewing it
    /// then); a holder's command counts as in flight until the returned guard drops.
    pub fn admit(&self, by: Presenter<'_>) -> (Result<Option<InFlight<'_>>, Held>, Option<Change>) {
        let mut slot = self.lock();
        let lapsed = self.lapse(&mut slot, Instant::now());
        let result = match slot.as_mut() {
            None => Ok(None),
            Some(h) if h.is(by) => {
                h.last_seen = Instant::now();
                h.in_flight += 1;
                Ok(Some(InFlight { lease: self, id: h.id.clone() }))
            }
            Some(h) => Err(Held(HolderInfo { client: h.client.clone(), since_s: h.since_s, owner: h.owner })),
        };
        (result, lapsed)
    }

    /// A holder's read (a state poll between commands) keeps its lease alive too.
    pub fn touch(&self, by: Presenter<'_>) {
        if by.lease.is_none() && by.socket.is_none() {
            return;
        }
        if let Some(h) = self.lock().as_mut().filter(|h| h.is(by)) {
            h.last_seen = Instant::now();
        }
    }

    /// Lapses a silent holder; the periodic sweep calls this so that every client hears of it.
    pub fn sweep(&self) -> Option<Change> {
        let mut slot = self.lock();
        self.lapse(&mut slot, Instant::now())
    }
}

/// A holder's command in progress: the lease does not lapse under it.
#[derive(Debug)]
pub struct InFlight<'a> {
    lease: &'a Lease,
    id: String,
}

impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        if let Some(h) = self.lease.lock().as_mut().filter(|h| h.id == self.id) {
            h.in_flight = h.in_flight.saturating_sub(1);
            h.last_seen = Instant::now();
        }
    }
}

/// 128 random bits, hex.
fn new_lease_id() -> String {
    use rand::Rng;
    let bytes: [u8; 16] = rand::rng().random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// What a request may do, by its route: read, e-stop, inject faults, take the lease, or command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Any valid token.
    Read,
    /// Any valid token, and never refused.
    Estop,
    /// The operator token; the lease is not checked (fault injection, the lease's own route).
    Operator,
    /// The operator token, and the lease.
    Command,
}

/// The access a route needs. `path` is the route inside `/api`.
pub fn access(method: &Method, path: &str) -> Access {
    let path = path.strip_prefix("/api").unwrap_or(path);
    if path == "/estop" {
        Access::Estop
    } else if method == Method::GET || method == Method::HEAD || (path.starts_with("/recordings/") && path.ends_with("/link")) {
        Access::Read
    } else if path == "/recordings/marker" {
        Access::Operator
    } else if path.starts_with("/sim/") || path == "/control" || path == "/tracker" || (path.starts_with("/poses/") && !path.ends_with("/apply")) {
        Access::Operator
    } else {
        Access::Command
    }
}

/// Checks a command against the role and the lease. The role first (403), then the lease (409).
pub fn check<'a>(app: &'a AppState, role: Role, needs: Access, by: Presenter<'_>) -> Result<Option<InFlight<'a>>, ApiError> {
    match needs {
        Access::Read | Access::Estop => {
            app.lease.touch(by);
            Ok(None)
        }
        Access::Operator | Access::Command if role == Role::Viewer => Err(ApiError::new(StatusCode::FORBIDDEN, "forbidden", "a viewer token may only read and watch; commands need the operator token")),
        Access::Operator => Ok(None),
        Access::Command => {
            let (result, lapsed) = app.lease.admit(by);
            if let Some(change) = lapsed {
                app.event("INFO", change);
            }
            Ok(result?)
        }
    }
}

/// The bearer token of a request, if any.
pub fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()).and_then(|v| v.strip_prefix("Bearer "))
}

/// The middleware on every route but health: a valid token (401), then the role and the lease.
/// The role goes into the request's extensions for the handlers that need it.
pub async fn authorize(State(app): State<AppState>, mut request: Request, next: Next) -> Response {
    let Some(role) = app.tokens.role(bearer(request.headers())) else {
        return ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", "missing or wrong bearer token").into_response();
    };
    let needs = access(request.method(), request.uri().path());
    let lease = request.headers().get(LEASE_HEADER).and_then(|v| v.to_str().ok()).map(str::to_string);
    let guard = match check(&app, role, needs, Presenter { lease: lease.as_deref(), socket: None }) {
        Ok(guard) => guard,
        Err(e) => return e.into_response(),
    };
    request.extensions_mut().insert(role);
    let response = next.run(request).await;
    drop(guard);
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    const REST: Presenter<'static> = Presenter { lease: None, socket: None };

    #[test]
    fn one_holder_at_a_time_and_force_takes_it_over() {
        let lease = Lease::new(10.0);
        let (id, change) = lease.take("script", false, REST, Owner::Rest, 1.0).unwrap();
        assert!(change.unwrap().contains("script took control"));
        // The holder renews and keeps its id; anyone else is refused, unless forcing.
        assert_eq!(lease.take("script", false, Presenter { lease: Some(&id), socket: None }, Owner::Rest, 2.0).unwrap().0, id);
        let held = lease.take("page", false, Presenter { lease: None, socket: Some(7) }, Owner::Socket(7), 2.0).unwrap_err();
        assert_eq!(held.0.client, "script");
        assert!(lease.admit(REST).0.is_err());
        assert!(lease.admit(Presenter { lease: Some("not-the-id"), socket: None }).0.is_err());
        assert!(lease.admit(Presenter { lease: Some(&id), socket: None }).0.unwrap().is_some());
        let (_, change) = lease.take("page", true, Presenter { lease: None, socket: Some(7) }, Owner::Socket(7), 3.0).unwrap();
        assert!(change.unwrap().contains("from script (forced)"));
        // The socket is the holder now, without presenting an id; the old id is worthless.
        assert!(lease.admit(Presenter { lease: None, socket: Some(7) }).0.is_ok_and(|g| g.is_some()));
        assert!(lease.admit(Presenter { lease: Some(&id), socket: None }).0.is_err());
        assert!(lease.release(Presenter { lease: Some(&id), socket: None }).is_err());
        assert!(lease.socket_closed(7).is_some());
        assert!(lease.holder().0.is_none());
        assert!(lease.admit(REST).0.unwrap().is_none(), "with no holder, every command passes");
    }

    #[test]
    fn a_silent_holder_lapses_but_not_while_a_command_is_in_flight() {
        let lease = Lease::new(0.05);
        let (id, _) = lease.take("script", false, REST, Owner::Rest, 0.0).unwrap();
        let by = Presenter { lease: Some(&id), socket: None };
        let (guard, _) = lease.admit(by);
        let guard = guard.unwrap();
        std::thread::sleep(Duration::from_millis(120));
        assert!(lease.sweep().is_none(), "a wait_s in flight keeps the lease");
        drop(guard);
        assert!(lease.sweep().is_none(), "the end of the command counts as activity");
        std::thread::sleep(Duration::from_millis(120));
        assert!(lease.sweep().unwrap().contains("lapsed"));
        assert!(lease.holder().0.is_none());
        assert!(lease.release(by).unwrap().is_none(), "releasing a lapsed lease is not an error");
    }

    #[test]
    fn routes_are_read_estop_operator_or_command() {
        assert_eq!(access(&Method::GET, "/api/state"), Access::Read);
        assert_eq!(access(&Method::POST, "/api/estop"), Access::Estop);
        assert_eq!(access(&Method::POST, "/api/sim/faults"), Access::Operator);
        assert_eq!(access(&Method::POST, "/api/tracker"), Access::Operator);
        assert_eq!(access(&Method::PUT, "/api/poses/look"), Access::Operator);
        assert_eq!(access(&Method::POST, "/api/poses/look/apply"), Access::Command);
        assert_eq!(access(&Method::POST, "/api/goto"), Access::Command);
        assert_eq!(access(&Method::POST, "/control"), Access::Operator);
        for (m, p) in [(Method::PUT, "/setpoints"), (Method::POST, "/target"), (Method::DELETE, "/target"), (Method::POST, "/calibrate"), (Method::PUT, "/gripper"), (Method::POST, "/reset")] {
            assert_eq!(access(&m, p), Access::Command, "{m} {p}");
        }
    }

    #[test]
    fn tokens_give_roles() {
        let t = Tokens { operator: "op-token".into(), viewer: Some("view-token".into()) };
        assert_eq!(t.role(Some("op-token")), Some(Role::Operator));
        assert_eq!(t.role(Some("view-token")), Some(Role::Viewer));
        assert_eq!(t.role(Some("op-toke")), None);
        assert_eq!(t.role(None), None);
        let no_viewer = Tokens { operator: "op-token".into(), viewer: None };
        assert_eq!(no_viewer.role(Some("view-token")), None);
    }
}
