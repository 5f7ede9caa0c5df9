//! The service's ids and clock: fresh opaque ids (models, sessions, recordings, MQTT clients)
//! and the time stamps on models and sessions. The library crates never make either.

use weldvision_measure::calibration::ModelStamp;

/// Now, as RFC 3339 UTC with millisecond precision.
pub fn now_rfc3339() -> String {
    let now = time::OffsetDateTime::now_utc();
    let now = now
        .replace_nanosecond(now.millisecond() as u32 * 1_000_000)
        .unwrap_or(now);
    now.format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_else(|_| "1970-01-01T00:00:00Z".into())
}

/// A fresh opaque model id.
pub fn new_id() -> String {
    uuid::Uuid::new_v4().simple().to_string()
}

/// A new model's stamp: a fresh id, `name`, made now.
pub fn model_stamp(name: Option<String>) -> ModelStamp {
    ModelStamp {
        id: new_id(),
        name,
        created_at: now_rfc3339(),
    }
}
