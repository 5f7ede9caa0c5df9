-- Running stream sessions as every replica sees them (one row per session, kept fresh by its
-- replica's heartbeat; `watched_until_ms` is another replica's lease on its live feed), the
-- feed's large messages and frames, and finished Rerun recordings any replica serves.
-- The same tables as migrations/postgres/0004, in SQLite's types.
CREATE TABLE live_sessions (
    session_id       TEXT PRIMARY KEY,
    replica          TEXT NOT NULL,
    info             TEXT NOT NULL,
    frames           BIGINT NOT NULL,
    heartbeat_ms     BIGINT NOT NULL,
    watched_until_ms BIGINT NOT NULL
);

CREATE TABLE live_blobs (
    id         INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id TEXT NOT NULL,
    at_ms      BIGINT NOT NULL,
    bytes      BLOB NOT NULL
);
CREATE INDEX live_blobs_at ON live_blobs (at_ms);

CREATE TABLE recordings (
    session_id  TEXT PRIMARY KEY,
    finished_ms BIGINT NOT NULL,
    bytes       BLOB NOT NULL
);
CREATE INDEX recordings_finished ON recordings (finished_ms);
