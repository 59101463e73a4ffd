//! Recordings in the browser: `GET /api/recordings` lists the `.rrd` files (the one being
//! written included), `GET /api/recordings/{name}` downloads one, `POST /api/recordings/marker`
//! puts an operator's note into the live recording's `events`, and rerun's web viewer is served
//! at `/viewer/` to open a file laid out by the recording's own blueprint.
//!
//! The viewer fetches the file itself and cannot send the bearer token, so the page first asks
//! `POST /api/recordings/{name}/link` for a link: `/files/{ticket}/{name}`, good for that one file
//! for [`LINK_TTL`]. The ticket is the credential; it never goes into the logs' spans (the trace
//! layer logs only the route).

use super::wire::{Marked, Recording, RecordingLink};
use super::{ApiError, AppState, ErrorBody, ErrorCode};
use crate::events::Level;
use axum::extract::rejection::JsonRejection;
use axum::extract::{Path as UrlPath, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, OnceLock, PoisonError};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How long a viewer link stays good.
pub const LINK_TTL: Duration = Duration::from_secs(15 * 60);
/// The most links kept at once (the oldest goes first).
const MAX_LINKS: usize = 64;
/// The longest operator note, characters.
pub const MAX_NOTE_CHARS: usize = 500;

/// The recordings directory, and the viewer links handed out.
#[derive(Debug)]
pub struct Recordings {
    pub dir: PathBuf,
    links: Mutex<HashMap<String, (String, Instant)>>,
}

impl Recordings {
    pub fn new(dir: PathBuf) -> Self {
        Self {
            dir,
            links: Mutex::new(HashMap::new()),
        }
    }

    fn links(&self) -> MutexGuard<'_, HashMap<String, (String, Instant)>> {
        self.links.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// A new ticket for `name`.
    fn link(&self, name: &str) -> String {
        use rand::Rng;
        let bytes: [u8; 16] = rand::rng().random();
        let ticket: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
        let mut links = self.links();
        let now = Instant::now();
        links.retain(|_, (_, until)| *until > now);
        while links.len() >= MAX_LINKS {
            let Some(oldest) = links
                .iter()
                .min_by_key(|(_, (_, until))| *until)
                .map(|(k, _)| k.clone())
            else {
                break;
            };
            links.remove(&oldest);
        }
        links.insert(ticket.clone(), (name.to_string(), now + LINK_TTL));
        ticket
    }

    /// Whether `ticket` opens `name` now.
    fn admits(&self, ticket: &str, name: &str) -> bool {
        self.links()
            .get(ticket)
            .is_some_and(|(n, until)| n == name && *until > Instant::now())
    }

    /// The files, by name: `{name, bytes, duration_s, live}`.
    pub fn list(&self, live: Option<&Path>) -> Vec<Recording> {
        let Ok(entries) = std::fs::read_dir(&self.dir) else {
            return Vec::new();
        };
        let now = SystemTime::now();
        let mut out: Vec<Recording> = entries
            .filter_map(Result::ok)
            .filter_map(|e| {
                let name = e.file_name().to_str()?.to_string();
                check_name(&name).ok()?;
                let meta = e.metadata().ok().filter(std::fs::Metadata::is_file)?;
                let is_live = live.is_some_and(|p| p.file_name().and_then(|n| n.to_str()) == Some(name.as_str()));
                // Started at the name's stamp (ms since the epoch); ended at its last write, or now.
                let end = if is_live { now } else { meta.modified().ok()? };
                let duration = started(&name)
                    .and_then(|s| end.duration_since(s).ok())
                    .map(|d| d.as_secs_f64());
                Some(Recording {
                    name,
                    bytes: meta.len(),
                    duration_s: duration,
                    live: is_live,
                })
            })
            .collect();
        out.sort_by(|a, b| a.name.cmp(&b.name));
        out
    }

    fn path(&self, name: &str) -> Result<PathBuf, ApiError> {
        check_name(name)?;
        let path = self.dir.join(name);
        if !path.is_file() {
            return Err(ApiError::new(ErrorCode::NotFound, format!("no recording {name:?}")));
        }
        Ok(path)
    }
}

/// When a `softarm-<ms>.rrd` file was started.
fn started(name: &str) -> Option<SystemTime> {
    let ms: u64 = name.strip_prefix("softarm-")?.strip_suffix(".rrd")?.parse().ok()?;
    UNIX_EPOCH.checked_add(Duration::from_millis(ms))
}

/// A recording's name: a plain `.rrd` file name, no path.
pub fn check_name(name: &str) -> Result<(), ApiError> {
    let stem = name.strip_suffix(".rrd").unwrap_or("");
    let ok = !stem.is_empty()
        && stem.len() <= 128
        && !stem.starts_with('.')
        && stem
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if ok {
        Ok(())
    } else {
        Err(ApiError::new(
            ErrorCode::NotFound,
            format!("{name:?} is not a recording's name (softarm-....rrd)"),
        ))
    }
}

#[utoipa::path(get, path = "/api/recordings", tag = "recordings", security(("bearer" = [])), responses((status = 200, description = "the .rrd files, the one being written (live) included; duration_s from the name's start stamp to the last write", body = Vec<Recording>), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
pub async fn list_recordings(State(app): State<AppState>) -> Json<Vec<Recording>> {
    let live = app.recorder.as_ref().map(|r| r.path.clone());
    let recordings = app.recordings.clone();
    let list = tokio::task::spawn_blocking(move || recordings.list(live.as_deref()))
        .await
        .unwrap_or_default();
    Json(list)
}

/// Streams a recording's bytes (the live one up to what is written so far).
async fn stream(path: &Path, name: &str) -> Result<Response, ApiError> {
    let file = tokio::fs::File::open(path)
        .await
        .map_err(|e| ApiError::new(ErrorCode::NotFound, format!("cannot open {name}: {e}")))?;
    let length = file.metadata().await.map(|m| m.len()).ok();
    let body = axum::body::Body::from_stream(tokio_util::io::ReaderStream::new(file));
    let mut response = (
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{name}\"")),
        ],
        body,
    )
        .into_response();
    if let Some(n) = length {
        response.headers_mut().insert(header::CONTENT_LENGTH, n.into());
    }
    Ok(response)
}

#[utoipa::path(get, path = "/api/recordings/{name}", tag = "recordings", security(("bearer" = [])), params(("name" = String, Path, description = "a file name from GET /api/recordings")), responses((status = 200, description = "the .rrd file", content_type = "application/octet-stream"), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 404, description = "no such recording", body = ErrorBody)))]
pub async fn get_recording(State(app): State<AppState>, UrlPath(name): UrlPath<String>) -> Result<Response, ApiError> {
    let path = app.recordings.path(&name)?;
    stream(&path, &name).await
}

#[utoipa::path(post, path = "/api/recordings/{name}/link", tag = "recordings", security(("bearer" = [])), params(("name" = String, Path, description = "a file name from GET /api/recordings")), responses((status = 200, description = "/files/{ticket}/{name}, which the web viewer at /viewer/?url=... fetches without a token, and for how long, s", body = RecordingLink), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 404, description = "no such recording", body = ErrorBody)))]
pub async fn link_recording(
    State(app): State<AppState>,
    UrlPath(name): UrlPath<String>,
) -> Result<Json<RecordingLink>, ApiError> {
    app.recordings.path(&name)?;
    let ticket = app.recordings.link(&name);
    Ok(Json(RecordingLink {
        url: format!("/files/{ticket}/{name}"),
        expires_s: LINK_TTL.as_secs(),
    }))
}

/// `GET /files/{ticket}/{name}`: a recording through a viewer link.
pub async fn get_linked(
    State(app): State<AppState>,
    UrlPath((ticket, name)): UrlPath<(String, String)>,
) -> Result<Response, ApiError> {
    if !app.recordings.admits(&ticket, &name) {
        return Err(ApiError::new(
            ErrorCode::NotFound,
            "no such link, or it has expired: ask POST /api/recordings/{name}/link again",
        ));
    }
    let path = app.recordings.path(&name)?;
    stream(&path, &name).await
}

/// `{"text": "..."}`: an operator's note.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MarkerBody {
    text: String,
}

#[utoipa::path(post, path = "/api/recordings/marker", tag = "recordings", security(("bearer" = [])), request_body = MarkerBody, responses((status = 200, description = "the note is in the live recording's events (and sent to every page)", body = Marked), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 409, description = "nothing is being recorded (--no-record)", body = ErrorBody), (status = 422, description = "an empty or too long note", body = ErrorBody)))]
pub async fn post_marker(
    State(app): State<AppState>,
    body: Result<Json<MarkerBody>, JsonRejection>,
) -> Result<Json<Marked>, ApiError> {
    let Json(body) = body?;
    // As the schema says: at most MAX_NOTE_CHARS as sent (the schema's maxLength counts the
    // spaces around the note too), no control character (C0, DEL or C1) anywhere, and one that
    // is not a space.
    let text = body.text.trim();
    if text.is_empty() || body.text.chars().count() > MAX_NOTE_CHARS || body.text.chars().any(char::is_control) {
        return Err(ApiError::new(
            ErrorCode::InvalidNote,
            format!("a note is 1 to {MAX_NOTE_CHARS} printable characters, with no control characters"),
        ));
    }
    let Some(recorder) = &app.recorder else {
        return Err(ApiError::new(
            ErrorCode::NotRecording,
            "the console is not recording (started with --no-record)",
        ));
    };
    let recording = recorder
        .path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("")
        .to_string();
    app.event(Level::Note, format!("operator note: {text}"));
    let time_s = app.shared.state.load().map_or(0.0, |s| s.time_s);
    Ok(Json(Marked { time_s, recording }))
}

/// rerun's web viewer, as the `re_web_viewer_server` crate ships it.
fn viewer() -> Option<&'static re_web_viewer_server::WebViewerData> {
    static DATA: OnceLock<Option<re_web_viewer_server::WebViewerData>> = OnceLock::new();
    DATA.get_or_init(|| {
        re_web_viewer_server::WebViewerData::load(None)
            .map_err(|e| tracing::warn!("the web viewer is not available: {e}"))
            .ok()
    })
    .as_ref()
}

/// `GET /viewer/...`: the web viewer's files.
pub async fn get_viewer(uri: axum::http::Uri) -> Response {
    let Some(data) = viewer() else {
        return ApiError::new(ErrorCode::NoViewer, "this build has no web viewer").into_response();
    };
    let file = uri.path().strip_prefix("/viewer").unwrap_or("");
    let (mime, bytes): (&str, &'static [u8]) = match file {
        "" => return axum::response::Redirect::permanent("/viewer/").into_response(),
        "/" | "/index.html" => ("text/html", data.index_html()),
        "/favicon.ico" => ("image/x-icon", data.favicon()),
        "/apple-touch-icon.png" => ("image/png", data.apple_touch_icon()),
        "/sw.js" => ("text/javascript", data.sw_js()),
        "/re_viewer.js" => ("text/javascript", data.viewer_js()),
        "/re_viewer_bg.wasm" => ("application/wasm", data.viewer_wasm()),
        "/signed-in" => ("text/html", data.signed_in_html()),
        "/signed-out" => ("text/html", data.signed_out_html()),
        _ => return ApiError::new(ErrorCode::NotFound, "no such viewer file").into_response(),
    };
    ([(header::CONTENT_TYPE, mime)], bytes).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_plain_rrd_files_and_links_open_one_file() {
        for good in ["softarm-1797471436151.rrd", "run_2.rrd"] {
            assert!(check_name(good).is_ok(), "{good}");
        }
        for bad in [
            "../etc/passwd",
            "a/b.rrd",
            ".rrd",
            ".hidden.rrd",
            "x.txt",
            "softarm",
            "%2e%2e.rrd",
            "a b.rrd",
        ] {
            assert!(check_name(bad).is_err(), "{bad}");
        }
        let r = Recordings::new(std::env::temp_dir());
        let ticket = r.link("a.rrd");
        assert!(r.admits(&ticket, "a.rrd"));
        assert!(!r.admits(&ticket, "b.rrd"));
        assert!(!r.admits("0000", "a.rrd"));
        assert_eq!(
            started("softarm-1000.rrd"),
            UNIX_EPOCH.checked_add(Duration::from_secs(1))
        );
    }
}
