//! The edges of the server: what a hostile or broken client meets before any handler.
//!
//! - Request bodies are capped (`server.max_body_bytes`): 413 with the JSON error, whether the
//!   client declares the length or streams it.
//! - No body is read before its request's token is checked (a request without one is a 401 on
//!   its headers alone), and a body must then arrive within `server.body_read_timeout_s`: 408
//!   `body_timeout` beyond. So an unauthenticated client cannot make the console hold its
//!   bodies, nor a slow one hold the control lease in flight.
//! - Websocket messages are capped (`server.max_ws_message_bytes`): the connection closes with
//!   1009 ("message too big").
//! - Websocket viewers are capped (`server.max_viewers`): 503 JSON beyond.
//! - A browser's `Origin` on `/ws` must name the host it connected to, or be one of
//!   `server.allowed_origins`.
//! - Headers must arrive within `server.header_read_timeout_s`, so that slow clients cannot
//!   hold connections open without sending a request.
//! - Connections that have not presented a valid token are capped (`server.max_connections`):
//!   past it the oldest of them is shed ([`super::connections`]), so that the descriptors never
//!   run out and an e-stop always connects.
//! - Nothing logged holds a token: `?token=` is redacted from traced URIs.
//! - Every answer says `X-Content-Type-Options: nosniff` and carries a Content-Security-Policy:
//!   the page's own scripts only, never framed ([`security_headers`]).
//!
//! None of this runs on the control loop's thread.

use super::{ApiError, ErrorCode};
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The caps, from `[server]`.
#[derive(Debug, Clone)]
pub struct Edges {
    pub allowed_origins: Arc<[String]>,
    pub max_body_bytes: usize,
    pub max_ws_message_bytes: usize,
    pub max_viewers: usize,
    pub header_read_timeout: Duration,
    pub body_read_timeout: Duration,
    pub max_connections: usize,
}

impl Edges {
    pub fn from_config(c: &crate::config::ServerConfig) -> Self {
        Self {
            allowed_origins: c
                .allowed_origins
                .iter()
                .map(|o| o.trim_end_matches('/').to_string())
                .collect(),
            max_body_bytes: c.max_body_bytes,
            max_ws_message_bytes: c.max_ws_message_bytes,
            max_viewers: c.max_viewers,
            header_read_timeout: softarm_hardware::rig::wait(c.header_read_timeout_s),
            body_read_timeout: softarm_hardware::rig::wait(c.body_read_timeout_s),
            max_connections: c.max_connections,
        }
    }
}

fn too_large(max: usize) -> Response {
    ApiError::new(
        ErrorCode::TooLarge,
        format!("the request body exceeds {max} bytes (server.max_body_bytes)"),
    )
    .into_response()
}

/// Refuses a declared body over the cap, on the headers alone. (A streamed one is cut off by
/// `DefaultBodyLimit` as it is read, and answered 413 `too_large` too.)
pub async fn refuse_declared_too_large(State(max): State<usize>, request: Request, next: Next) -> Response {
    let declared = request
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse::<u64>().ok());
    if declared.is_some_and(|n| n > max as u64) {
        return too_large(max);
    }
    next.run(request).await
}

/// Reads the body, once the route's guard (`access::authorize`) has checked the token: within
/// `server.body_read_timeout_s` (408 `body_timeout` beyond) and the cap (413). A JSON body must
/// be an object: serde would take an array for a struct's fields in order, which the OpenAPI
/// does not allow. Answers the request with its body read, or the refusal.
pub async fn read_body(edges: &Edges, request: Request) -> Result<Request, Response> {
    let max = edges.max_body_bytes;
    let (parts, body) = request.into_parts();
    let bytes = match tokio::time::timeout(edges.body_read_timeout, axum::body::to_bytes(body, max)).await {
        Ok(Ok(bytes)) => bytes,
        Ok(Err(_)) => return Err(too_large(max)),
        Err(_) => {
            return Err(super::ApiError::new(
                ErrorCode::BodyTimeout,
                format!(
                    "the request body did not arrive within {:.0} s (server.body_read_timeout_s)",
                    edges.body_read_timeout.as_secs_f64()
                ),
            )
            .into_response())
        }
    };
    let json = parts
        .headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|t| t.starts_with("application/json"));
    if json
        && bytes
            .iter()
            .find(|b| !b.is_ascii_whitespace())
            .is_some_and(|b| *b != b'{')
        && !bytes.trim_ascii().eq_ignore_ascii_case(b"null")
    {
        return Err(super::ApiError::new(ErrorCode::InvalidBody, "the body must be a JSON object").into_response());
    }
    Ok(Request::from_parts(parts, axum::body::Body::from(bytes)))
}

/// A browser's Origin must name the host it connected to, or be allowed by the config; clients
/// that send none (scripts) pass.
pub fn origin_allowed(headers: &HeaderMap, allowed: &[String]) -> bool {
    let Some(origin) = headers.get(header::ORIGIN) else {
        return true;
    };
    let Ok(origin) = origin.to_str() else { return false };
    let origin = origin.trim_end_matches('/');
    if allowed.iter().any(|a| a == origin) {
        return true;
    }
    let Some(Ok(host)) = headers.get(header::HOST).map(|h| h.to_str()) else {
        return false;
    };
    origin.split_once("://").is_some_and(|(_, rest)| rest == host)
}

/// One websocket viewer's place among `max_viewers`; given back on drop.
#[derive(Debug)]
pub struct ViewerSlot(Arc<AtomicUsize>);

impl ViewerSlot {
    /// A place, if fewer than `max` are taken.
    pub fn take(count: &Arc<AtomicUsize>, max: usize) -> Option<Self> {
        count
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| (n < max).then_some(n + 1))
            .ok()
            .map(|_| Self(count.clone()))
    }
}

impl Drop for ViewerSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Replaces the value of every `token=` query parameter with `REDACTED`.
pub fn redact(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(at) = rest.find("token=") {
        let starts_param = at == 0 || matches!(rest.as_bytes()[at - 1], b'?' | b'&');
        let (head, tail) = rest.split_at(at + "token=".len());
        out.push_str(head);
        if starts_param {
            let end = tail.find(['&', ' ', '#', '"']).unwrap_or(tail.len());
            out.push_str("REDACTED");
            rest = &tail[end..];
        } else {
            rest = tail;
        }
    }
    out.push_str(rest);
    out
}

/// The trace span of a request, with any token in its URI redacted.
pub fn redacted_span(request: &axum::http::Request<axum::body::Body>) -> tracing::Span {
    tracing::debug_span!("request", method = %request.method(), uri = %redact(&request.uri().to_string()), version = ?request.version())
}

/// The page's Content-Security-Policy: its own scripts, styles and connections only (no inline
/// script, no eval), JPEG frames drawn from blobs, never framed by another site.
pub const PAGE_CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

/// rerun's web viewer (`/viewer/`) runs its own inline loader and compiles WebAssembly: it is
/// only kept from being framed.
pub const VIEWER_CSP: &str = "frame-ancestors 'none'";

/// `X-Content-Type-Options: nosniff` on every answer, and a Content-Security-Policy: the page's,
/// or the recordings viewer's under `/viewer`.
pub async fn security_headers(request: Request, next: Next) -> Response {
    let viewer = request.uri().path().starts_with("/viewer");
    let mut response = next.run(request).await;
    let headers = response.headers_mut();
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        header::HeaderValue::from_static("nosniff"),
    );
    let csp = if viewer { VIEWER_CSP } else { PAGE_CSP };
    headers.insert(header::CONTENT_SECURITY_POLICY, header::HeaderValue::from_static(csp));
    response
}

/// Serves `router` on `listener` over HTTP/1.1 until `shutdown` resolves, as `axum::serve` does,
/// plus a header-read timeout: a connection that has not sent a request's headers within
/// `header_read_timeout` is closed. Upgraded connections (websockets) are not affected.
pub async fn serve_http(
    listener: tokio::net::TcpListener,
    router: axum::Router,
    edges: &Edges,
    shutdown: impl std::future::Future<Output = ()>,
) {
    use hyper_util::rt::{TokioIo, TokioTimer};
    let header_read_timeout = edges.header_read_timeout;
    let connections = Arc::new(super::connections::Connections::new(edges.max_connections));
    let (closing, _) = tokio::sync::watch::channel(());
    let open = Arc::new(());
    tokio::pin!(shutdown);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                Err(e) => {
                    // Out of file descriptors, say: wait, rather than spin.
                    tracing::warn!("accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        let _ = stream.set_nodelay(true);
        // Each request carries its connection (the rate limits' key; a valid token marks it).
        let connection = connections.open();
        let tower = hyper_util::service::TowerToHyperService::new(router.clone());
        let on_request = connection.clone();
        let service = hyper::service::service_fn(move |mut request: hyper::Request<hyper::body::Incoming>| {
            request.extensions_mut().insert(on_request.clone());
            hyper::service::Service::call(&tower, request)
        });
        let mut closing = closing.subscribe();
        let open = open.clone();
        let connections = connections.clone();
        tokio::spawn(async move {
            let mut builder = hyper::server::conn::http1::Builder::new();
            builder
                .timer(TokioTimer::new())
                .header_read_timeout(header_read_timeout);
            let conn = builder.serve_connection(TokioIo::new(stream), service).with_upgrades();
            tokio::pin!(conn);
            tokio::select! {
                _ = conn.as_mut() => {}
                // Shed to make room: dropped at once, its socket closed.
                () = connection.shed() => {}
                _ = closing.changed() => {
                    conn.as_mut().graceful_shutdown();
                    let _ = conn.await;
                }
            }
            connections.close(connection.id);
            drop(open);
        });
    }
    drop(listener);
    let _ = closing.send(());
    // In-flight requests finish (bounded: a `wait_s` is cut short by the request timeout).
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    while Arc::strong_count(&open) > 1 && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_redacted_from_uris() {
        assert_eq!(redact("/ws?token=abc123"), "/ws?token=REDACTED");
        assert_eq!(
            redact("http://h/?x=1&token=abc&y=2"),
            "http://h/?x=1&token=REDACTED&y=2"
        );
        assert_eq!(redact("/api/state"), "/api/state");
        assert_eq!(redact("/a?mytoken=keep"), "/a?mytoken=keep");
    }

    #[test]
    fn origins_are_the_host_or_configured() {
        let mut h = HeaderMap::new();
        h.insert(header::HOST, "127.0.0.1:8080".parse().unwrap());
        assert!(origin_allowed(&h, &[]), "no Origin: a script");
        h.insert(header::ORIGIN, "http://127.0.0.1:8080".parse().unwrap());
        assert!(origin_allowed(&h, &[]));
        h.insert(header::ORIGIN, "http://evil.example".parse().unwrap());
        assert!(!origin_allowed(&h, &[]));
        assert!(origin_allowed(&h, &["http://evil.example".to_string()]));
    }

    #[test]
    fn viewer_slots_are_capped_and_given_back() {
        let count = Arc::new(AtomicUsize::new(0));
        let a = ViewerSlot::take(&count, 2).unwrap();
        let _b = ViewerSlot::take(&count, 2).unwrap();
        assert!(ViewerSlot::take(&count, 2).is_none());
        drop(a);
        assert!(ViewerSlot::take(&count, 2).is_some());
    }
}
