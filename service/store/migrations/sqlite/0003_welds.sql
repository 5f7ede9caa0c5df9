-- Weld records (API.md "Weld records"): one row per weld, its body the record JSON, the columns
-- what lists filter on and what a running writer updates; one row per stored frame.
CREATE TABLE welds (
    weld_id      TEXT PRIMARY KEY,
    part         TEXT,
    status       TEXT NOT NULL,
    verdict      TEXT,
    started_at   TEXT NOT NULL,
    heartbeat_ms BIGINT NOT NULL,
    frames       BIGINT NOT NULL,
    body         TEXT NOT NULL
);
CREATE INDEX welds_started ON welds (started_at, weld_id);

CREATE TABLE weld_frames (
    weld_id TEXT NOT NULL REFERENCES welds(weld_id) ON DELETE CASCADE,
    n       BIGINT NOT NULL,
    seq     BIGINT NOT NULL,
    body    TEXT NOT NULL,
    PRIMARY KEY (weld_id, n)
);
