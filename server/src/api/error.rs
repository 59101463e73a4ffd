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

/// A client mistake, answered as `{"error": {"code", "message"}}`.
#[derive(Debug, Clone)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (
            self.status,
            Json(json!({"error": {"code": self.code, "message": self.message}})),
        )
            .into_response()
    }
}

impl From<JsonRejection> for ApiError {
    fn from(r: JsonRejection) -> Self {
        let code = match &r {
            JsonRejection::JsonSyntaxError(_) => "bad_json",
            JsonRejection::MissingJsonContentType(_) => "not_json",
            JsonRejection::JsonDataError(_) => "invalid_body",
            _ if r.status() == StatusCode::PAYLOAD_TOO_LARGE => "too_large",
            _ => "bad_request",
        };
        ApiError::new(r.status(), code, r.body_text())
    }
}

impl From<crate::vision::OutsideImage> for ApiError {
    fn from(e: crate::vision::OutsideImage) -> Self {
        ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "out_of_range", e.to_string())
    }
}

impl From<crate::servo::service::QueueFull> for ApiError {
    fn from(e: crate::servo::service::QueueFull) -> Self {
        ApiError::new(StatusCode::TOO_MANY_REQUESTS, "busy", e.to_string())
    }
}
