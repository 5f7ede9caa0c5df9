-- Camera models and their immutable revisions. A revision's body is the model JSON of API.md.
CREATE TABLE models (
    id         TEXT PRIMARY KEY,
    name       TEXT NOT NULL,
    created_at TEXT NOT NULL,
    latest     INTEGER NOT NULL
);

CREATE TABLE revisions (
    model_id   TEXT NOT NULL REFERENCES models(id) ON DELETE CASCADE,
    revision   INTEGER NOT NULL,
    created_at TEXT NOT NULL,
    source     TEXT NOT NULL,
    rms_px     REAL,
    body       TEXT NOT NULL,
    PRIMARY KEY (model_id, revision)
);
