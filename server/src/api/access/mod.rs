//! Who may command: the two roles and the control lease (docs/interface.md "Control and roles").
//!
//! - **Roles.** The operator token commands; the viewer token only reads. The role is checked
//!   first (403 `forbidden`), then the lease (409 `control_held`).
//! - **The lease.** At most one client holds it: a REST client that presents its id in
//!   `X-Softarm-Lease`, or the websocket connection that took it. While it is held, every other
//!   client's commands are refused; with no holder every operator command is accepted.
//! - **Lapse.** The lease lapses after `server.lease_timeout_s` without a command or a renewal
//!   from its holder. A request in flight (a `wait_s`, a calibration) keeps it alive, and a REST
//!   holder's reads do (a script polling the state between commands). A websocket's pings and
//!   pongs keep its connection, not its lease: the page renews it (`take_control` again) while
//!   its tab is visible and its operator has used it, so a hidden or idle page lapses. It lapses
//!   at once when that websocket closes.
//!
//! E-stop is never refused to a valid token. `/api/sim/faults` needs the operator token but
//! ignores the lease, so that a test rig can inject faults while a script holds control.

use super::{ApiError, AppState, ErrorCode};
use crate::events::Level;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, Method};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::Mutex;
use std::time::{Duration, Instant};

mod lease;
pub mod rate;
pub mod session;
pub use lease::*;

/// The header a REST client presents its lease in.
pub const LEASE_HEADER: &str = "x-softarm-lease";

/// What a valid token may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
        let viewer = self
            .viewer
            .as_ref()
            .is_some_and(|v| constant_time_eq(given.as_bytes(), v.as_bytes()));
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
    } else if method == Method::GET
        || method == Method::HEAD
        || (path.starts_with("/recordings/") && path.ends_with("/link"))
        || path == "/logout"
    {
        Access::Read
    } else if path == "/recordings/marker"
        || path.starts_with("/sim/")
        || path == "/control"
        || path == "/tracker"
        || (path.starts_with("/poses/") && !path.ends_with("/apply"))
    {
        Access::Operator
    } else {
        Access::Command
    }
}

/// Checks a command against the role and the lease. The role first (403), then the lease (409).
pub fn check<'a>(
    app: &'a AppState,
    role: Role,
    needs: Access,
    by: Presenter<'_>,
) -> Result<Option<InFlight<'a>>, ApiError> {
    match needs {
        Access::Read | Access::Estop => {
            app.lease.touch(by);
            Ok(None)
        }
        Access::Operator | Access::Command if role == Role::Viewer => Err(ApiError::new(
            ErrorCode::Forbidden,
            "a viewer token may only read and watch; commands need the operator token",
        )),
        Access::Operator => Ok(None),
        Access::Command => {
            let (result, lapsed) = app.lease.admit(by);
            if let Some(change) = lapsed {
                app.event(Level::Info, change);
            }
            Ok(result?)
        }
    }
}

/// The role a request's credentials give, and whether the session cookie gave it: `token` (the
/// bearer token, or the websocket's `?token=`) when the request has one (a wrong one is refused,
/// whatever cookie comes with it), else the page's session.
pub fn credentials(app: &AppState, token: Option<&str>, headers: &HeaderMap) -> Option<(Role, bool)> {
    match token {
        Some(token) => app.tokens.role(Some(token)).map(|role| (role, false)),
        None => app.sessions.role(headers).map(|role| (role, true)),
    }
}

/// The bearer token of a request, if any.
pub fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
}

/// The middleware on every route but health: a valid token (401), then the role and the lease,
/// then the body ([`super::edges::read_body`]): none is read for a request refused on its headers.
/// The role goes into the request's extensions for the handlers that need it.
pub async fn authorize(State(app): State<AppState>, mut request: Request, next: Next) -> Response {
    let Some((role, by_cookie)) = credentials(&app, bearer(request.headers()), request.headers()) else {
        return ApiError::new(
            ErrorCode::Unauthorized,
            "missing or wrong bearer token (or no session: log in with the URL serve printed)",
        )
        .into_response();
    };
    let reads = matches!(*request.method(), Method::GET | Method::HEAD);
    if by_cookie && !reads && !session::same_origin(request.headers(), &app.edges.allowed_origins) {
        return ApiError::new(
            ErrorCode::BadOrigin,
            "a command on the session cookie must come from the console's own page (its Origin, or Sec-Fetch-Site: same-origin)",
        )
        .into_response();
    }
    let connection = request
        .extensions()
        .get::<std::sync::Arc<super::connections::Connection>>()
        .cloned();
    if let Some(c) = &connection {
        c.authenticated();
    }
    if let Some(route) = rate::Costly::of(request.method(), request.uri().path()) {
        if let Err(wait) = app
            .rate
            .admit(route, role, connection.as_ref().map(|c| c.id), Instant::now())
        {
            return rate_limited(route, wait);
        }
    }
    let needs = access(request.method(), request.uri().path());
    let lease = request
        .headers()
        .get(LEASE_HEADER)
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    let guard = match check(
        &app,
        role,
        needs,
        Presenter {
            lease: lease.as_deref(),
            socket: None,
        },
    ) {
        Ok(guard) => guard,
        Err(e) => return e.into_response(),
    };
    request.extensions_mut().insert(role);
    // Only now, with the token checked, is the body read.
    let request = match super::edges::read_body(&app.edges, request).await {
        Ok(request) => request,
        Err(refused) => return refused,
    };
    let response = next.run(request).await;
    drop(guard);
    response
}

/// 429 `rate_limited`, with `Retry-After` in whole seconds (at least 1).
fn rate_limited(route: rate::Costly, wait: Duration) -> Response {
    let mut response = ApiError::new(
        ErrorCode::RateLimited,
        format!(
            "{} is limited per token and per connection: try again in {:.1} s",
            route.route(),
            wait.as_secs_f64()
        ),
    )
    .into_response();
    let seconds = wait.as_secs_f64().ceil().max(1.0) as u64;
    response.headers_mut().insert(header::RETRY_AFTER, seconds.into());
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    const REST: Presenter<'static> = Presenter {
        lease: None,
        socket: None,
    };

    #[test]
    fn one_holder_at_a_time_and_force_takes_it_over() {
        let lease = Lease::new(10.0);
        let (id, change) = lease.take("script", false, REST, Owner::Rest, 1.0).unwrap();
        assert!(change.unwrap().contains("script took control"));
        // The holder renews and keeps its id; anyone else is refused, unless forcing.
        assert_eq!(
            lease
                .take(
                    "script",
                    false,
                    Presenter {
                        lease: Some(&id),
                        socket: None
                    },
                    Owner::Rest,
                    2.0
                )
                .unwrap()
                .0,
            id
        );
        let held = lease
            .take(
                "page",
                false,
                Presenter {
                    lease: None,
                    socket: Some(7),
                },
                Owner::Socket(7),
                2.0,
            )
            .unwrap_err();
        assert_eq!(held.0.client, "script");
        assert!(lease.admit(REST).0.is_err());
        assert!(lease
            .admit(Presenter {
                lease: Some("not-the-id"),
                socket: None
            })
            .0
            .is_err());
        assert!(lease
            .admit(Presenter {
                lease: Some(&id),
                socket: None
            })
            .0
            .unwrap()
            .is_some());
        let (_, change) = lease
            .take(
                "page",
                true,
                Presenter {
                    lease: None,
                    socket: Some(7),
                },
                Owner::Socket(7),
                3.0,
            )
            .unwrap();
        assert!(change.unwrap().contains("from script (forced)"));
        // The socket is the holder now, without presenting an id; the old id is worthless.
        assert!(lease
            .admit(Presenter {
                lease: None,
                socket: Some(7)
            })
            .0
            .is_ok_and(|g| g.is_some()));
        assert!(lease
            .admit(Presenter {
                lease: Some(&id),
                socket: None
            })
            .0
            .is_err());
        assert!(lease
            .release(Presenter {
                lease: Some(&id),
                socket: None
            })
            .is_err());
        assert!(lease.socket_closed(7).is_some());
        assert!(lease.holder().0.is_none());
        assert!(
            lease.admit(REST).0.unwrap().is_none(),
            "with no holder, every command passes"
        );
    }

    #[test]
    fn a_silent_holder_lapses_but_not_while_a_command_is_in_flight() {
        let lease = Lease::new(0.05);
        let (id, _) = lease.take("script", false, REST, Owner::Rest, 0.0).unwrap();
        let by = Presenter {
            lease: Some(&id),
            socket: None,
        };
        let (guard, _) = lease.admit(by);
        let guard = guard.unwrap();
        std::thread::sleep(Duration::from_millis(120));
        assert!(lease.sweep().is_none(), "a wait_s in flight keeps the lease");
        drop(guard);
        assert!(lease.sweep().is_none(), "the end of the command counts as activity");
        std::thread::sleep(Duration::from_millis(120));
        assert!(lease.sweep().unwrap().contains("lapsed"));
        assert!(lease.holder().0.is_none());
        assert!(
            lease.release(by).unwrap().is_none(),
            "releasing a lapsed lease is not an error"
        );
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
        for (m, p) in [
            (Method::PUT, "/setpoints"),
            (Method::POST, "/target"),
            (Method::DELETE, "/target"),
            (Method::POST, "/calibrate"),
            (Method::PUT, "/gripper"),
            (Method::POST, "/reset"),
        ] {
            assert_eq!(access(&m, p), Access::Command, "{m} {p}");
        }
    }

    #[test]
    fn tokens_give_roles() {
        let t = Tokens {
            operator: "op-token".into(),
            viewer: Some("view-token".into()),
        };
        assert_eq!(t.role(Some("op-token")), Some(Role::Operator));
        assert_eq!(t.role(Some("view-token")), Some(Role::Viewer));
        assert_eq!(t.role(Some("op-toke")), None);
        assert_eq!(t.role(None), None);
        let no_viewer = Tokens {
            operator: "op-token".into(),
            viewer: None,
        };
        assert_eq!(no_viewer.role(Some("view-token")), None);
    }
}
