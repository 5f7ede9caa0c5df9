//! Wire types that several results share: a covariance with its parameter names, and a
//! warning. Owns only these two, so that models and poses can both use them.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A covariance matrix and the names of its parameters, in the order of its rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Covariance {
    /// Parameter names, e.g. `fx, fy, cx, cy, k1, …` then `rx, ry, rz, tx, ty, tz` for a pose
    /// (the grid → camera Rodrigues vector and translation, mm).
    pub params: Vec<String>,
    /// The matrix, row-major (units: the parameters' own, squared).
    pub matrix: Vec<Vec<f64>>,
}

/// Something the user should know about a result; `code` is stable, `message` plain words.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Warning {
    pub code: String,
    pub message: String,
}

impl Warning {
    pub fn new(code: &str, message: impl Into<String>) -> Self {
        Self {
            code: code.to_string(),
            message: message.into(),
        }
    }
}
