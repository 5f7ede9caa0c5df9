//! The RFC 9457 problem+json body every error response carries.
//! Owns the shape only; which error maps to which status lives in the service's http layer.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// An error response (`application/problem+json`, RFC 9457).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Problem {
    /// A URI naming the kind of problem: `urn:weldvision:problem:<code>`.
    #[serde(rename = "type")]
    pub type_: String,
    /// A short, fixed summary of the kind of problem.
    pub title: String,
    /// The HTTP status code.
    pub status: u16,
    /// What went wrong with this request and what to change.
    pub detail: String,
    /// A stable machine-readable code, e.g. `pattern_not_found`, `too_few_views`,
    /// `unsupported_image`, `model_not_found`, `payload_too_large`, `invalid_parameter`.
    pub code: String,
}
