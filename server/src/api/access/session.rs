//! The page's sessions: `serve` prints a one-time login URL (a code valid for
//! [`LOGIN_CODE_VALID`], usable once), and the page exchanges the code, or a token its operator
//! types, for an `HttpOnly`, `SameSite=Strict` session cookie. The token itself never reaches
//! the page's address, its history or `localStorage`. Sessions live in memory: they end when
//! the console restarts (and so on a token change, which needs one), and on "Log out".

use super::Role;
use axum::http::{header, HeaderMap};
use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The session cookie's name.
pub const COOKIE: &str = "softarm_session";
/// How long a printed login code may be used.
pub const LOGIN_CODE_VALID: Duration = Duration::from_secs(60);
/// The most sessions held at once; a new one past that ends the oldest.
const MAX_SESSIONS: usize = 64;

#[derive(Debug, Default)]
struct Inner {
    /// Unused login codes: the role each gives, and until when.
    codes: HashMap<String, (Role, Instant)>,
    /// Open sessions: the role, and when each was opened (for the oldest to go first).
    sessions: HashMap<String, (Role, Instant)>,
}

/// The login codes not yet used and the sessions open.
#[derive(Debug, Default)]
pub struct Sessions {
    inner: Mutex<Inner>,
}

impl Sessions {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// A new login code for `role`, valid for [`LOGIN_CODE_VALID`] and usable once.
    pub fn login_code(&self, role: Role) -> String {
        let code = random_id();
        let mut inner = self.lock();
        let now = Instant::now();
        inner.codes.retain(|_, (_, until)| *until > now);
        inner.codes.insert(code.clone(), (role, now + LOGIN_CODE_VALID));
        code
    }

    /// Spends `code`: a new session's id and role if it is a code still unused and in time.
    pub fn redeem(&self, code: &str) -> Option<(String, Role)> {
        let mut inner = self.lock();
        let now = Instant::now();
        inner.codes.retain(|_, (_, until)| *until > now);
        let key = inner
            .codes
            .keys()
            .find(|k| super::constant_time_eq(k.as_bytes(), code.as_bytes()))?
            .clone();
        let (role, _) = inner.codes.remove(&key)?;
        drop(inner);
        Some((self.open(role), role))
    }

    /// A new session for `role` (a valid token was typed); its id.
    pub fn open(&self, role: Role) -> String {
        let id = random_id();
        let mut inner = self.lock();
        if inner.sessions.len() >= MAX_SESSIONS {
            if let Some(oldest) = inner
                .sessions
                .iter()
                .min_by_key(|(_, (_, at))| *at)
                .map(|(k, _)| k.clone())
            {
                inner.sessions.remove(&oldest);
            }
        }
        inner.sessions.insert(id.clone(), (role, Instant::now()));
        id
    }

    /// The role of the session a request's cookie names, if it is open.
    pub fn role(&self, headers: &HeaderMap) -> Option<Role> {
        let id = cookie(headers)?;
        let inner = self.lock();
        inner
            .sessions
            .iter()
            .find(|(k, _)| super::constant_time_eq(k.as_bytes(), id.as_bytes()))
            .map(|(_, (role, _))| *role)
    }

    /// Ends the session a request's cookie names ("Log out"); whether there was one.
    pub fn close(&self, headers: &HeaderMap) -> bool {
        let Some(id) = cookie(headers) else { return false };
        self.lock().sessions.remove(id).is_some()
    }
}

/// The session id in a request's `Cookie` header, if any.
fn cookie(headers: &HeaderMap) -> Option<&str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|pair| pair.trim().split_once('='))
        .find(|(name, _)| *name == COOKIE)
        .map(|(_, value)| value)
}

/// The `Set-Cookie` value that opens session `id`, or (None) ends it in the browser: `HttpOnly`
/// and `SameSite=Strict` always, `Secure` when the request came over TLS (a proxy in front says
/// so in `X-Forwarded-Proto`).
pub fn set_cookie(id: Option<&str>, request: &HeaderMap) -> String {
    let secure = request
        .get("x-forwarded-proto")
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.eq_ignore_ascii_case("https"));
    let (value, expiry) = match id {
        Some(id) => (id, ""),
        None => ("", "; Max-Age=0"),
    };
    format!(
        "{COOKIE}={value}; Path=/; HttpOnly; SameSite=Strict{}{expiry}",
        if secure { "; Secure" } else { "" }
    )
}

/// Whether a request authenticated by the cookie comes from the console's own page: an
/// `Origin` that names the host it reached (or one `server.allowed_origins` allows), or
/// `Sec-Fetch-Site: same-origin`. A page elsewhere that makes the browser send the cookie (it
/// cannot read it) is refused.
pub fn same_origin(headers: &HeaderMap, allowed: &[String]) -> bool {
    let fetch_site = headers
        .get("sec-fetch-site")
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v == "same-origin");
    fetch_site || (headers.contains_key(header::ORIGIN) && crate::api::edges::origin_allowed(headers, allowed))
}

/// 128 random bits, hex.
fn random_id() -> String {
    use rand::Rng;
    let bytes: [u8; 16] = rand::rng().random();
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn with_cookie(value: &str) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::COOKIE, value.parse().unwrap());
        h
    }

    #[test]
    fn a_code_opens_one_session_once_and_log_out_ends_it() {
        let sessions = Sessions::default();
        let code = sessions.login_code(Role::Operator);
        let (id, role) = sessions.redeem(&code).unwrap();
        assert_eq!(role, Role::Operator);
        assert!(sessions.redeem(&code).is_none(), "a code is usable once");
        assert!(sessions.redeem("not-a-code").is_none());
        let headers = with_cookie(&format!("theme=dark; {COOKIE}={id}"));
        assert_eq!(sessions.role(&headers), Some(Role::Operator));
        assert_eq!(sessions.role(&with_cookie(&format!("{COOKIE}=forged"))), None);
        assert!(sessions.close(&headers));
        assert_eq!(sessions.role(&headers), None, "logged out");
    }

    #[test]
    fn the_cookie_is_http_only_and_strict_and_secure_behind_tls() {
        let plain = set_cookie(Some("abc"), &HeaderMap::new());
        assert_eq!(plain, format!("{COOKIE}=abc; Path=/; HttpOnly; SameSite=Strict"));
        let mut tls = HeaderMap::new();
        tls.insert("x-forwarded-proto", "https".parse().unwrap());
        assert!(set_cookie(Some("abc"), &tls).ends_with("; Secure"));
        assert!(set_cookie(None, &HeaderMap::new()).ends_with("Max-Age=0"));
    }

    #[test]
    fn sessions_past_the_cap_end_the_oldest() {
        let sessions = Sessions::default();
        let first = sessions.open(Role::Viewer);
        for _ in 0..MAX_SESSIONS {
            sessions.open(Role::Operator);
        }
        assert_eq!(sessions.role(&with_cookie(&format!("{COOKIE}={first}"))), None);
        assert_eq!(sessions.lock().sessions.len(), MAX_SESSIONS);
    }

    #[test]
    fn a_cookie_command_needs_the_pages_own_origin() {
        let mut h = HeaderMap::new();
        h.insert(header::HOST, "127.0.0.1:8080".parse().unwrap());
        assert!(!same_origin(&h, &[]), "no Origin and no Sec-Fetch-Site");
        h.insert(header::ORIGIN, "http://evil.example".parse().unwrap());
        assert!(!same_origin(&h, &[]));
        h.insert(header::ORIGIN, "http://127.0.0.1:8080".parse().unwrap());
        assert!(same_origin(&h, &[]));
        let mut fetch = HeaderMap::new();
        fetch.insert("sec-fetch-site", "same-origin".parse().unwrap());
        assert!(same_origin(&fetch, &[]));
    }
}
