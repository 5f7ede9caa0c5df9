//! The content address of uploaded bytes: what a stored image is named by on the wire
//! (`sha256` in a view report, `GET /v1/images/{sha256}`).

use sha2::{Digest, Sha256};

/// The SHA-256 of `bytes` as 64 lower-case hex digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}
