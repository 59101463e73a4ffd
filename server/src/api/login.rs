//! The page's login: `POST /api/login` exchanges the printed one-time code (or a token the
//! operator types) for the session cookie, `GET /api/session` says whose session a request
//! carries, and `POST /api/logout` ends it (see [`super::access::session`]).

use super::access::session::{self, set_cookie};
use super::access::Role;
use super::wire::{LoggedOut, Session};
use super::{ApiError, AppState, ErrorBody, ErrorCode};
use crate::events::Level;
use axum::extract::rejection::JsonRejection;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;

/// The longest code or token the exchange reads, in characters.
const MAX_SECRET_CHARS: usize = 256;

/// The code of the login URL `serve` printed, or a token typed.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub(crate) enum LoginBody {
    Code(CodeLogin),
    Token(TokenLogin),
}

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct CodeLogin {
    /// The code of the login URL `serve` printed (after `#login=`): valid 60 s, once.
    #[schema(min_length = 1, max_length = 256)]
    code: String,
}

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct TokenLogin {
    /// The operator's or a viewer's token, typed.
    #[schema(min_length = 1, max_length = 256)]
    token: String,
}

fn role_name(role: Role) -> &'static str {
    match role {
        Role::Operator => "operator",
        Role::Viewer => "viewer",
    }
}

/// The login exchange reads its body as the guarded routes do: within
/// `server.body_read_timeout_s`, and refused past `server.max_body_bytes`.
pub(super) async fn body_in_time(State(app): State<AppState>, request: Request, next: Next) -> Response {
    match super::edges::read_body(&app.edges, request).await {
        Ok(request) => next.run(request).await,
        Err(refused) => refused,
    }
}

#[utoipa::path(post, path = "/api/login", tag = "control", request_body = LoginBody, responses((status = 200, description = "the role: the session cookie is set (HttpOnly, SameSite=Strict)", body = Session), (status = 400, description = "bad JSON", body = ErrorBody), (status = 401, description = "a wrong, used or expired code, or a wrong token", body = ErrorBody), (status = 403, description = "bad_origin: a page elsewhere", body = ErrorBody), (status = 413, description = "body too large", body = ErrorBody), (status = 415, description = "not JSON", body = ErrorBody), (status = 422, description = "neither or both of code and token, or an unknown field", body = ErrorBody)))]
pub(super) async fn post_login(
    State(app): State<AppState>,
    headers: HeaderMap,
    body: Result<Json<LoginBody>, JsonRejection>,
) -> Result<Response, ApiError> {
    if !super::edges::origin_allowed(&headers, &app.edges.allowed_origins) {
        return Err(ApiError::new(
            ErrorCode::BadOrigin,
            "the Origin header does not match the host (server.allowed_origins adds others)",
        ));
    }
    let Json(body) = body.map_err(|e| match e {
        // Neither shape (no code and no token, both, or another field): say what is wanted.
        JsonRejection::JsonDataError(_) => ApiError::new(
            ErrorCode::InvalidBody,
            "give one of code (the login URL's) or token, and nothing else",
        ),
        e => e.into(),
    })?;
    let secret = match &body {
        LoginBody::Code(c) => &c.code,
        LoginBody::Token(t) => &t.token,
    };
    if secret.is_empty() || secret.chars().count() > MAX_SECRET_CHARS {
        return Err(ApiError::new(
            ErrorCode::InvalidBody,
            format!("a code or a token has 1 to {MAX_SECRET_CHARS} characters"),
        ));
    }
    let (id, role, how) = match body {
        LoginBody::Code(CodeLogin { code }) => {
            let (id, role) = app.sessions.redeem(&code).ok_or_else(|| {
                ApiError::new(
                    ErrorCode::Unauthorized,
                    "that login code is wrong, used or more than 60 s old: restart the console for a new one, or type the token",
                )
            })?;
            (id, role, "a login code")
        }
        LoginBody::Token(TokenLogin { token }) => {
            let role = app
                .tokens
                .role(Some(&token))
                .ok_or_else(|| ApiError::new(ErrorCode::Unauthorized, "wrong token"))?;
            (app.sessions.open(role), role, "its token")
        }
    };
    app.event(
        Level::Info,
        format!("login: a {} session opened with {how}", role_name(role)),
    );
    let cookie = set_cookie(Some(&id), &headers);
    let session = Session {
        role: role_name(role).into(),
        cookie: None,
    };
    Ok(([(header::SET_COOKIE, cookie)], Json(session)).into_response())
}

#[utoipa::path(get, path = "/api/session", tag = "control", security(("bearer" = [])), responses((status = 200, description = "the role of the request's token or session, and whether a session cookie carried it", body = Session), (status = 401, description = "no session and no token", body = ErrorBody)))]
pub(super) async fn get_session(headers: HeaderMap, axum::Extension(role): axum::Extension<Role>) -> Json<Session> {
    Json(Session {
        role: role_name(role).into(),
        cookie: Some(super::access::bearer(&headers).is_none()),
    })
}

#[utoipa::path(post, path = "/api/logout", tag = "control", security(("bearer" = [])), responses((status = 200, description = "whether the session ended (false: the request carried none); the cookie is cleared", body = LoggedOut), (status = 401, description = "no session and no token", body = ErrorBody), (status = 403, description = "bad_origin: a cookie from a page elsewhere", body = ErrorBody)))]
pub(super) async fn post_logout(State(app): State<AppState>, headers: HeaderMap) -> Response {
    let ended = app.sessions.close(&headers);
    if ended {
        app.event(Level::Info, "login: a session logged out");
    }
    (
        [(header::SET_COOKIE, session::set_cookie(None, &headers))],
        Json(LoggedOut { logged_out: ended }),
    )
        .into_response()
}
