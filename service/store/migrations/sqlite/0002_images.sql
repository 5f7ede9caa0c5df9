-- Calibration input images by SHA-256, for --images-in-db.
CREATE TABLE images (
    sha256 TEXT PRIMARY KEY,
    bytes  BLOB NOT NULL
);
