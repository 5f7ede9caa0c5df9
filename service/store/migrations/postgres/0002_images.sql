-- Calibration input images by SHA-256, for --images-in-db (stateless replicas share them).
CREATE TABLE images (
    sha256 TEXT PRIMARY KEY,
    bytes  BYTEA NOT NULL
);
