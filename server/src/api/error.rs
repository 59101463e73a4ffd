//! The API's error: `{"error": {"code", "message"}}` with its HTTP status, and the
//! conversions from the extractors' and the services' errors.

use super::*;

/// The error body, for the OpenAPI description.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
pub struct ErrorDetail {
    /// snake_case, stable: scripts may match on it.
    pub code: String,
    pub message: String,
}

/// Each code an error answers, with its HTTP status: the one place a status is chosen. The
/// codes are snake_case and stable: scripts match on them.
macro_rules! error_codes {
    ($($variant:ident = $code:literal => $status:ident,)*) => {
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum ErrorCode {
            $($variant,)*
        }

        impl ErrorCode {
            pub const ALL: &'static [ErrorCode] = &[$(ErrorCode::$variant,)*];

            /// The code on the wire.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $(ErrorCode::$variant => $code,)*
                }
            }

            pub const fn status(self) -> StatusCode {
                match self {
                    $(ErrorCode::$variant => StatusCode::$status,)*
                }
            }
        }
    };
}

error_codes! {
    BadJson = "bad_json" => BAD_REQUEST,
    BadQuery = "bad_query" => BAD_REQUEST,
    BadRequest = "bad_request" => BAD_REQUEST,
    Unauthorized = "unauthorized" => UNAUTHORIZED,
    Forbidden = "forbidden" => FORBIDDEN,
    BadOrigin = "bad_origin" => FORBIDDEN,
    NotFound = "not_found" => NOT_FOUND,
    NoPose = "no_pose" => NOT_FOUND,
    NoViewer = "no_viewer" => NOT_FOUND,
    NotSimulated = "not_simulated" => NOT_FOUND,
    MethodNotAllowed = "method_not_allowed" => METHOD_NOT_ALLOWED,
    Calibrating = "calibrating" => CONFLICT,
    CalibrationFailed = "calibration_failed" => CONFLICT,
    ControlHeld = "control_held" => CONFLICT,
    FaultPersists = "fault_persists" => CONFLICT,
    Halted = "halted" => CONFLICT,
    Identifying = "identifying" => CONFLICT,
    NotCalibrated = "not_calibrated" => CONFLICT,
    NotRecording = "not_recording" => CONFLICT,
    TooLarge = "too_large" => PAYLOAD_TOO_LARGE,
    BodyTimeout = "body_timeout" => REQUEST_TIMEOUT,
    NotJson = "not_json" => UNSUPPORTED_MEDIA_TYPE,
    InvalidBody = "invalid_body" => UNPROCESSABLE_ENTITY,
    InvalidMessage = "invalid_message" => UNPROCESSABLE_ENTITY,
    InvalidFault = "invalid_fault" => UNPROCESSABLE_ENTITY,
    InvalidName = "invalid_name" => UNPROCESSABLE_ENTITY,
    InvalidNote = "invalid_note" => UNPROCESSABLE_ENTITY,
    InvalidSettings = "invalid_settings" => UNPROCESSABLE_ENTITY,
    InvalidSetting = "invalid_setting" => UNPROCESSABLE_ENTITY,
    NotLive = "not_live" => UNPROCESSABLE_ENTITY,
    UnknownKey = "unknown_key" => UNPROCESSABLE_ENTITY,
    OutOfRange = "out_of_range" => UNPROCESSABLE_ENTITY,
    TooMany = "too_many" => UNPROCESSABLE_ENTITY,
    Unreachable = "unreachable" => UNPROCESSABLE_ENTITY,
    Busy = "busy" => TOO_MANY_REQUESTS,
    RateLimited = "rate_limited" => TOO_MANY_REQUESTS,
    Internal = "internal" => INTERNAL_SERVER_ERROR,
    NotSaved = "not_saved" => INSUFFICIENT_STORAGE,
    LoopUnresponsive = "loop_unresponsive" => SERVICE_UNAVAILABLE,
    NoFrame = "no_frame" => SERVICE_UNAVAILABLE,
    SaveFailed = "save_failed" => SERVICE_UNAVAILABLE,
    ServoStopped = "servo_stopped" => SERVICE_UNAVAILABLE,
    Starting = "starting" => SERVICE_UNAVAILABLE,
    Timeout = "timeout" => SERVICE_UNAVAILABLE,
    TooManyViewers = "too_many_viewers" => SERVICE_UNAVAILABLE,
    VisionFailed = "vision_failed" => SERVICE_UNAVAILABLE,
}

/// An error answered as `{"error": {"code", "message"}}`, with its code's status.
#[derive(Debug, Clone)]
pub struct ApiError {
    pub code: ErrorCode,
    pub message: String,
}

impl ApiError {
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }

    pub fn status(&self) -> StatusCode {
        self.code.status()
    }

    /// A worker that panicked or was cancelled (a `spawn_blocking` that did not return): the
    /// server's fault, not the client's, so a 500 `internal`, and logged.
    pub fn internal(e: tokio::task::JoinError) -> Self {
        tracing::error!("a request's worker failed: {e}");
        Self::new(ErrorCode::Internal, format!("the request's worker failed: {e}"))
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        let body = ErrorBody {
            error: ErrorDetail {
                code: self.code.as_str().into(),
                message: self.message,
            },
        };
        (status, Json(body)).into_response()
    }
}

impl From<JsonRejection> for ApiError {
    fn from(r: JsonRejection) -> Self {
        let code = match &r {
            JsonRejection::JsonSyntaxError(_) => ErrorCode::BadJson,
            JsonRejection::MissingJsonContentType(_) => ErrorCode::NotJson,
            JsonRejection::JsonDataError(_) => ErrorCode::InvalidBody,
            _ if r.status() == StatusCode::PAYLOAD_TOO_LARGE => ErrorCode::TooLarge,
            _ => ErrorCode::BadRequest,
        };
        ApiError::new(code, r.body_text())
    }
}

impl From<crate::vision::OutsideImage> for ApiError {
    fn from(e: crate::vision::OutsideImage) -> Self {
        ApiError::new(ErrorCode::OutOfRange, e.to_string())
    }
}

impl From<crate::servo::service::QueueFull> for ApiError {
    fn from(e: crate::servo::service::QueueFull) -> Self {
        ApiError::new(ErrorCode::Busy, e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_code_is_distinct_snake_case_and_an_error_status() {
        let mut seen = std::collections::HashSet::new();
        for code in ErrorCode::ALL {
            let s = code.as_str();
            assert!(seen.insert(s), "{s} twice");
            assert!(s.chars().all(|c| c.is_ascii_lowercase() || c == '_'), "{s}");
            assert!(
                code.status().is_client_error() || code.status().is_server_error(),
                "{s}"
            );
        }
        assert_eq!(ErrorCode::Busy.status(), StatusCode::TOO_MANY_REQUESTS);
    }

    #[tokio::test]
    async fn a_worker_that_panics_is_a_500_internal() {
        let joined = tokio::task::spawn_blocking(|| -> u32 { panic!("a worker's bug") }).await;
        let e = joined.map_err(ApiError::internal).unwrap_err();
        assert_eq!(
            (e.status(), e.code.as_str()),
            (StatusCode::INTERNAL_SERVER_ERROR, "internal")
        );
    }
}
