//! Judging a weld's frames against its tolerance bands (API.md "Weld records"): a value out of
//! band for `min_frames` consecutive confident frames opens an event, the next confident frame
//! in band closes it; doubtful frames move nothing. Statistics and the verdict at the end.
//! Owns that rule and the statistics (pure); storing and publishing are the recorder's.

use std::collections::BTreeMap;

use weldvision_api::{QuantityStats, RecordRequest, Verdict, WeldEvent, WeldFrame, JUDGED};

/// The value of quantity `name` in a frame.
fn value(frame: &WeldFrame, name: &str) -> Option<f64> {
    match name {
        "width_mm" => frame.width_mm,
        "max_depth_mm" => frame.max_depth_mm,
        _ => None,
    }
    .filter(|v| v.is_finite())
}

/// Whether a frame moves no event: its width confidence is below `min_confidence`, or it has
/// none of the judged quantities.
pub fn doubtful(frame: &WeldFrame, min_confidence: f64) -> bool {
    frame.confidence.is_some_and(|c| c < min_confidence)
        || JUDGED.iter().all(|q| value(frame, q).is_none())
}

/// What a frame did to the events.
#[derive(Debug, Clone, PartialEq)]
pub enum Change {
    /// An event opened: `min_frames` consecutive confident frames out of band (no end yet).
    Opened(WeldEvent),
    /// An event closed, ending at its last out-of-band frame.
    Closed(WeldEvent),
}

/// One band's state between frames.
#[derive(Debug, Clone)]
struct Band {
    name: &'static str,
    band: [f64; 2],
    /// Consecutive confident frames out of band, and the run's first and latest frame.
    run: u32,
    first: Option<WeldEvent>,
    open: Option<WeldEvent>,
    /// The latest out-of-band frame of the open event.
    last_out: Option<(u64, Option<f64>, Option<[f64; 3]>)>,
}

/// How far `v` lies outside `band` (0 inside).
fn outside(v: f64, [lo, hi]: [f64; 2]) -> f64 {
    if v < lo {
        lo - v
    } else if v > hi {
        v - hi
    } else {
        0.0
    }
}

impl Band {
    fn push(&mut self, frame: &WeldFrame, v: f64, min_frames: u32) -> Option<Change> {
        if outside(v, self.band) == 0.0 {
            self.run = 0;
            self.first = None;
            return self.close().map(Change::Closed);
        }
        let worse = |e: &mut WeldEvent| {
            if outside(v, self.band) > outside(e.worst, self.band) {
                e.worst = v;
            }
        };
        if let Some(e) = self.open.as_mut() {
            worse(e);
            self.last_out = Some((frame.seq, frame.t_ms, frame.cnc));
            return None;
        }
        self.run += 1;
        let e = self.first.get_or_insert_with(|| WeldEvent {
            quantity: self.name.to_string(),
            from_seq: frame.seq,
            to_seq: None,
            from_t_ms: frame.t_ms,
            to_t_ms: None,
            cnc_from: frame.cnc,
            cnc_to: None,
            worst: v,
            band: self.band,
        });
        if outside(v, self.band) > outside(e.worst, self.band) {
            e.worst = v;
        }
        if self.run < min_frames {
            return None;
        }
        let opened = self.first.take()?;
        self.last_out = Some((frame.seq, frame.t_ms, frame.cnc));
        self.open = Some(opened.clone());
        Some(Change::Opened(opened))
    }

    /// Closes the open event at its last out-of-band frame.
    fn close(&mut self) -> Option<WeldEvent> {
        let mut e = self.open.take()?;
        if let Some((seq, t, cnc)) = self.last_out.take() {
            e.to_seq = Some(seq);
            e.to_t_ms = t;
            e.cnc_to = cnc;
        }
        Some(e)
    }
}

/// A record's judge: fed frames in order, it says when events open and close and, at the end,
/// gives the statistics, the events and the verdict.
#[derive(Debug, Clone)]
pub struct Judge {
    min_frames: u32,
    min_confidence: f64,
    bands: Vec<Band>,
    values: BTreeMap<&'static str, Vec<f64>>,
    events: Vec<WeldEvent>,
    /// Frames taken so far.
    pub frames: u64,
    /// Frames taken so far that were not doubtful.
    pub measured: u64,
    /// Doubtful frames taken so far (they moved no event).
    pub doubtful: u64,
}

/// What a judged record comes to.
#[derive(Debug, Clone, PartialEq)]
pub struct Judgement {
    /// Statistics of each judged quantity over the confident frames, by name (`width_mm`,
    /// `max_depth_mm`); a quantity without values is left out.
    pub stats: BTreeMap<String, QuantityStats>,
    /// Every event, ordered by its first frame, then by quantity.
    pub events: Vec<WeldEvent>,
    /// `Incomplete` with fewer than `min_frames` confident frames, else `Fail` with any event and
    /// `Pass` without.
    pub verdict: Verdict,
    /// Frames judged in all.
    pub frames: u64,
    /// Frames that were not doubtful.
    pub measured: u64,
    /// Doubtful frames (they moved no event).
    pub doubtful: u64,
}

impl Judge {
    /// A judge of `record`'s tolerance bands with its `min_frames` (at least 1) and
    /// `min_confidence`.
    pub fn new(record: &RecordRequest) -> Self {
        Self {
            min_frames: record.min_frames.max(1),
            min_confidence: record.min_confidence,
            bands: record
                .tolerance
                .bands()
                .into_iter()
                .map(|(name, band)| Band {
                    name,
                    band,
                    run: 0,
                    first: None,
                    open: None,
                    last_out: None,
                })
                .collect(),
            values: BTreeMap::new(),
            events: Vec::new(),
            frames: 0,
            measured: 0,
            doubtful: 0,
        }
    }

    /// Whether `frame` is doubtful under this record's `min_confidence`.
    pub fn is_doubtful(&self, frame: &WeldFrame) -> bool {
        doubtful(frame, self.min_confidence)
    }

    /// Takes the next frame; the events it opened or closed.
    pub fn push(&mut self, frame: &WeldFrame) -> Vec<Change> {
        self.frames += 1;
        if self.is_doubtful(frame) {
            self.doubtful += 1;
            return Vec::new();
        }
        self.measured += 1;
        for q in JUDGED {
            if let Some(v) = value(frame, q) {
                self.values.entry(q).or_default().push(v);
            }
        }
        let mut changes = Vec::new();
        for b in &mut self.bands {
            let Some(v) = value(frame, b.name) else {
                continue;
            };
            if let Some(c) = b.push(frame, v, self.min_frames) {
                if let Change::Closed(e) = &c {
                    self.events.push(e.clone());
                }
                changes.push(c);
            }
        }
        changes
    }

    /// Ends the record: events still open close at their last out-of-band frame (returned as
    /// changes), then the statistics, every event in the order it opened, and the verdict.
    pub fn finish(mut self) -> (Judgement, Vec<Change>) {
        let mut changes = Vec::new();
        for b in &mut self.bands {
            if let Some(e) = b.close() {
                self.events.push(e.clone());
                changes.push(Change::Closed(e));
            }
        }
        self.events.sort_by(|a, b| {
            a.from_seq
                .cmp(&b.from_seq)
                .then(a.quantity.cmp(&b.quantity))
        });
        let verdict = if self.measured < self.min_frames as u64 {
            Verdict::Incomplete
        } else if self.events.is_empty() {
            Verdict::Pass
        } else {
            Verdict::Fail
        };
        let stats = self
            .values
            .into_iter()
            .filter_map(|(q, v)| Some((q.to_string(), stats(v)?)))
            .collect();
        (
            Judgement {
                stats,
                events: self.events,
                verdict,
                frames: self.frames,
                measured: self.measured,
                doubtful: self.doubtful,
            },
            changes,
        )
    }
}

/// Mean, extremes, sample standard deviation and the 5th/95th percentiles of `v`.
pub fn stats(mut v: Vec<f64>) -> Option<QuantityStats> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let mean = v.iter().sum::<f64>() / n as f64;
    let var = if n > 1 {
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    let pct = |p: f64| {
        let x = p * (n - 1) as f64;
        let (i, f) = (x.floor() as usize, x - x.floor());
        let j = (i + 1).min(n - 1);
        v[i] + (v[j] - v[i]) * f
    };
    Some(QuantityStats {
        n: n as u64,
        mean,
        min: v[0],
        max: v[n - 1],
        std: var.sqrt(),
        p05: pct(0.05),
        p95: pct(0.95),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use weldvision_api::Tolerance;

    fn record(min_frames: u32) -> RecordRequest {
        RecordRequest {
            weld_id: "w".into(),
            part: None,
            tolerance: Tolerance {
                width_mm: Some([5.5, 6.5]),
                max_depth_mm: None,
            },
            min_frames,
            min_confidence: 0.5,
            append: false,
        }
    }

    fn frame(seq: u64, width: Option<f64>, confidence: f64) -> WeldFrame {
        WeldFrame {
            seq,
            t_ms: Some(seq as f64 * 10.0),
            cnc: Some([seq as f64, 0.0, 0.0]),
            width_mm: width,
            width_min_mm: None,
            width_max_mm: None,
            width_filtered_mm: None,
            confidence: Some(confidence),
            max_depth_mm: None,
            position_mm: None,
            robot: None,
            seam_base_mm: None,
            warnings: vec![],
            doubtful: false,
        }
    }

    /// Runs widths (None: no width; negative confidence marks a doubtful frame) through a judge.
    fn judge(widths: &[(Option<f64>, f64)], min_frames: u32) -> (Judgement, Vec<Change>) {
        let mut j = Judge::new(&record(min_frames));
        let mut changes = Vec::new();
        for (i, &(w, c)) in widths.iter().enumerate() {
            changes.extend(j.push(&frame(i as u64, w, c)));
        }
        let (out, end) = j.finish();
        changes.extend(end);
        (out, changes)
    }

    #[test]
    fn three_frames_out_open_an_event_and_the_first_in_band_closes_it() {
        let w = |v: f64| (Some(v), 0.9);
        let (j, changes) = judge(
            &[
                w(6.0),
                w(6.7),
                w(6.8),
                w(6.9),
                w(7.2),
                w(6.6),
                w(6.1),
                w(6.0),
            ],
            3,
        );
        assert_eq!(j.verdict, Verdict::Fail);
        assert_eq!(j.events.len(), 1);
        let e = &j.events[0];
        assert_eq!((e.from_seq, e.to_seq), (1, Some(5)));
        assert_eq!((e.from_t_ms, e.to_t_ms), (Some(10.0), Some(50.0)));
        assert_eq!(e.cnc_from, Some([1.0, 0.0, 0.0]));
        assert_eq!(e.worst, 7.2);
        assert!(matches!(&changes[0], Change::Opened(o) if o.from_seq == 1 && o.to_seq.is_none()));
        assert!(matches!(&changes[1], Change::Closed(c) if c.to_seq == Some(5)));
        // Two frames out are not enough.
        let (j, _) = judge(&[w(6.0), w(6.7), w(6.8), w(6.0), w(4.0), w(4.1)], 3);
        assert_eq!((j.verdict, j.events.len()), (Verdict::Pass, 0));
    }

    #[test]
    fn doubtful_frames_neither_open_nor_close_and_are_counted() {
        let (j, _) = judge(
            &[
                (Some(7.0), 0.9),
                (Some(7.0), 0.9),
                (Some(6.0), 0.2), // doubtful: in band but does not reset the run
                (None, 0.9),      // no width: doubtful
                (Some(7.1), 0.9), // third confident frame out: opens at seq 0
                (Some(6.0), 0.1), // doubtful: does not close
                (Some(7.3), 0.9),
            ],
            3,
        );
        assert_eq!((j.frames, j.measured, j.doubtful), (7, 4, 3));
        assert_eq!(j.events.len(), 1);
        assert_eq!((j.events[0].from_seq, j.events[0].to_seq), (0, Some(6)));
        assert_eq!(j.events[0].worst, 7.3);
        assert_eq!(j.stats["width_mm"].n, 4);
    }

    #[test]
    fn too_few_confident_frames_are_incomplete_and_stats_are_exact() {
        let (j, _) = judge(&[(Some(6.0), 0.9), (Some(6.0), 0.1)], 3);
        assert_eq!(j.verdict, Verdict::Incomplete);
        let s = stats((1..=101).map(f64::from).collect()).unwrap();
        assert_eq!((s.n, s.min, s.max, s.mean), (101, 1.0, 101.0, 51.0));
        assert!((s.p05 - 6.0).abs() < 1e-12 && (s.p95 - 96.0).abs() < 1e-12);
        assert!((s.std - (101.0 * 102.0 / 12.0f64).sqrt()).abs() < 1e-9);
        assert_eq!(stats(vec![2.0]).unwrap().std, 0.0);
        assert!(stats(vec![]).is_none());
    }
}
