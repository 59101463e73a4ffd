//! Rate limits on the routes that cost the console real work on its two cores: finding the
//! features (OpenCV on the newest frame), calibrating, solving the IK for a goto, and encoding a
//! JPEG still. Each is a token bucket kept twice, per token (so that a viewer who floods a route
//! uses up the viewer token's budget, never the operator's) and per connection (so that one
//! client of a shared token cannot use it all); a request must find room in both. Everyone on
//! loopback has the same address, so addresses are not keys. Beyond: 429 `rate_limited` with
//! `Retry-After`.
//!
//! The page's own use (a click at a time) and `examples/pick_and_place.py`'s (a features call
//! per step, a still per snapshot) stay far below: the limits are for loops, not hands.

use super::Role;
use axum::http::Method;
use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The routes that are limited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Costly {
    Features,
    Calibrate,
    Goto,
    CameraJpg,
}

/// A bucket's size (a burst) and how fast it refills, per second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    pub burst: f64,
    pub per_s: f64,
}

impl Costly {
    /// The limited route a request is for, if it is one. `path` is inside `/api` or not.
    pub fn of(method: &Method, path: &str) -> Option<Self> {
        let path = path.strip_prefix("/api").unwrap_or(path);
        match (method.as_str(), path) {
            ("GET", "/features") => Some(Self::Features),
            ("POST", "/calibrate") => Some(Self::Calibrate),
            ("POST", "/goto") => Some(Self::Goto),
            ("GET", "/camera.jpg") => Some(Self::CameraJpg),
            _ => None,
        }
    }

    pub fn route(self) -> &'static str {
        match self {
            Self::Features => "GET /api/features",
            Self::Calibrate => "POST /api/calibrate",
            Self::Goto => "POST /api/goto",
            Self::CameraJpg => "GET /api/camera.jpg",
        }
    }

    /// Per token, and per connection.
    pub fn limits(self) -> (Limit, Limit) {
        let l = |burst, per_s| Limit { burst, per_s };
        match self {
            Self::Features => (l(40.0, 20.0), l(20.0, 10.0)),
            // A calibration moves the arm for seconds: a few may queue, not a stream of them.
            Self::Calibrate => (l(6.0, 0.5), l(4.0, 0.25)),
            Self::Goto => (l(40.0, 20.0), l(20.0, 10.0)),
            // The live video is the websocket's; a still is for a snapshot.
            Self::CameraJpg => (l(60.0, 30.0), l(30.0, 15.0)),
        }
    }
}

/// Who a bucket belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Key {
    Token(Role),
    Connection(u64),
}

impl Key {
    /// This key's limit on `route`.
    fn limit(self, route: Costly) -> Limit {
        let (per_token, per_connection) = route.limits();
        match self {
            Self::Token(_) => per_token,
            Self::Connection(_) => per_connection,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    tokens: f64,
    at: Instant,
}

impl Bucket {
    fn refilled(self, limit: Limit, now: Instant) -> f64 {
        (self.tokens + limit.per_s * now.saturating_duration_since(self.at).as_secs_f64()).min(limit.burst)
    }
}

/// Every bucket; a full one is the same as none, and is dropped when the map grows.
#[derive(Debug, Default)]
pub struct RateLimits {
    buckets: Mutex<HashMap<(Costly, Key), Bucket>>,
}

/// How many buckets before the full ones are swept out (closed connections leave theirs).
const SWEEP_AT: usize = 4096;

impl RateLimits {
    /// Takes one request's room from the token's and the connection's buckets (a request with no
    /// connection, from a test's router, has only the token's), or says how long until there is
    /// room in both. Nothing is taken from either when one is empty.
    pub fn admit(&self, route: Costly, role: Role, connection: Option<u64>, now: Instant) -> Result<(), Duration> {
        let mut buckets = self.buckets.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        // Each key with its limit and the room it has now.
        let keys = [Some(Key::Token(role)), connection.map(Key::Connection)].map(|key| {
            key.map(|key| {
                let limit = key.limit(route);
                let room = buckets
                    .get(&(route, key))
                    .map_or(limit.burst, |b| b.refilled(limit, now));
                (key, limit, room)
            })
        });
        let wait = keys
            .iter()
            .flatten()
            .filter(|(_, _, room)| *room < 1.0)
            .map(|(_, limit, room)| Duration::from_secs_f64((1.0 - room) / limit.per_s))
            .max();
        if let Some(wait) = wait {
            return Err(wait);
        }
        for (key, _, room) in keys.into_iter().flatten() {
            buckets.insert(
                (route, key),
                Bucket {
                    tokens: room - 1.0,
                    at: now,
                },
            );
        }
        if buckets.len() > SWEEP_AT {
            buckets.retain(|(route, key), b| {
                let limit = key.limit(*route);
                b.refilled(limit, now) < limit.burst
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_burst_then_the_rate_per_token_and_per_connection() {
        let limits = RateLimits::default();
        let t0 = Instant::now();
        let (per_token, per_connection) = Costly::Features.limits();
        // One connection: its own bucket runs out first.
        for _ in 0..per_connection.burst as usize {
            limits.admit(Costly::Features, Role::Viewer, Some(1), t0).unwrap();
        }
        let wait = limits.admit(Costly::Features, Role::Viewer, Some(1), t0).unwrap_err();
        assert!(
            (wait.as_secs_f64() - 1.0 / per_connection.per_s).abs() < 1e-6,
            "{wait:?}"
        );
        // Another connection of the same token has the token's rest.
        let rest = (per_token.burst - per_connection.burst) as usize;
        for _ in 0..rest {
            limits.admit(Costly::Features, Role::Viewer, Some(2), t0).unwrap();
        }
        assert!(limits.admit(Costly::Features, Role::Viewer, Some(3), t0).is_err());
        // The operator's token, and another route, are not touched.
        limits.admit(Costly::Features, Role::Operator, Some(4), t0).unwrap();
        limits.admit(Costly::Goto, Role::Viewer, Some(1), t0).unwrap();
        // Room comes back at the rate.
        let later = t0 + Duration::from_secs_f64(1.0 / per_connection.per_s);
        limits.admit(Costly::Features, Role::Viewer, Some(5), later).unwrap();
    }

    #[test]
    fn the_limited_routes_by_method_and_path() {
        assert_eq!(Costly::of(&Method::GET, "/api/features"), Some(Costly::Features));
        assert_eq!(Costly::of(&Method::POST, "/calibrate"), Some(Costly::Calibrate));
        assert_eq!(Costly::of(&Method::GET, "/api/state"), None);
        assert_eq!(Costly::of(&Method::GET, "/api/goto"), None);
    }
}
