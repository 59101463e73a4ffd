//! The console's page, embedded in the binary: `softarm serve` serves it from wherever it is
//! started. `server.web_dir` serves a directory instead (for working on the page without
//! rebuilding). The build embeds `web/` as it is, `web/vendor` included once
//! `scripts/setup.sh` has copied uPlot there.

use axum::http::{header, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use include_dir::{include_dir, Dir};

static WEB: Dir<'static> = include_dir!("$CARGO_MANIFEST_DIR/../web");

/// An embedded file by its path in `web/` ("" is the page).
pub fn file(path: &str) -> Option<&'static [u8]> {
    WEB.get_file(web_path(path)).map(include_dir::File::contents)
}

/// A request's path as a path in `web/`: "/" is the page.
fn web_path(path: &str) -> &str {
    let path = path.trim_start_matches('/');
    if path.is_empty() {
        "index.html"
    } else {
        path
    }
}

/// Serves the embedded page and its files; anything else is a 404.
pub async fn embedded(uri: Uri) -> Response {
    match file(uri.path()) {
        Some(bytes) => {
            let mime = mime_guess::from_path(web_path(uri.path())).first_or_octet_stream();
            (
                [
                    (header::CONTENT_TYPE, mime.as_ref().to_string()),
                    (header::CACHE_CONTROL, "no-cache".to_string()),
                ],
                bytes,
            )
                .into_response()
        }
        None => (StatusCode::NOT_FOUND, "not found").into_response(),
    }
}
