//! Bead-width tracking on RAW grey frames (PAW paper IV-C, then edges as curves, tracking, confidence): owns the
//! per-frame edge curves in raw pixels and the state between frames; never undistorts, never converts to mm.
//!
//! Per frame and edge: on a fresh start a window around the landmark (the seed at first) and the
//! paper's smoothing → Canny → Otsu → Hough → three selection rules ([`coarse`]) give a line;
//! then grey profiles across the edge are traced along the whole visible edge ([`trace`]),
//! centred on the last frame's curve once tracking, and a robust smoothing curve is fitted
//! through their sub-pixel gradient peaks ([`curve`]): real edges ripple. The measuring run
//! ([`run`]) is where both curves are data and bound a band; both edges go out sampled at
//! matched sections from the pool end, and `width_profile` turns them into local widths on the
//! work surface; how sure the frame is of its width is [`confidence`]'s. Without seeds the bead
//! is found first ([`find`]).

mod clip;
pub mod coarse;
mod confidence;
mod curve;
mod edge;
mod find;
mod lines;
mod repeat;
mod run;
mod trace;

use opencv::core::{Mat, CV_8UC1, CV_8UC3, CV_8UC4};
use opencv::imgproc;
use opencv::prelude::*;

use self::coarse::Prior;
use self::confidence::{beside_note, judge, lit_note, width_u_px, LIT_CONFIDENCE};
use self::edge::{implausible, perp, refine_edge, Edge, EdgeCurve};
use self::lines::V2;
use crate::grey::{GreyView, Sample};
use crate::region::{DecodedPart, Reads, Region};
use crate::VisionError;

/// How to start: two pixels, one on each bead edge (the PAW paper's two clicks); `None` finds
/// the bead automatically.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WidthConfig {
    /// One pixel `[x, y]` on each bead edge, raw px; `None` finds the bead automatically.
    pub seeds: Option<[[f64; 2]; 2]>,
}

/// What a Rerun view would draw for one frame (raw pixels).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WidthDebug {
    /// The coarse windows, x, y, w, h.
    pub windows: Vec<[i32; 4]>,
    /// Every Hough segment of the right orientation (and the automatic finder's lines).
    pub candidate_lines: Vec<[[f64; 2]; 2]>,
    /// The segments step 7 chose, one per edge found.
    pub chosen_lines: Vec<[[f64; 2]; 2]>,
    /// Each window's filtered image and edge map, only while images are captured
    /// ([`WidthTracker::capture_images`]).
    pub images: Vec<coarse::WindowImages>,
}

/// One frame's result.
#[derive(Debug, Clone)]
pub struct WidthFrame {
    /// Sub-pixel points on each edge (inliers of the curve fits), raw pixels, in seed order;
    /// `None` when an edge was not found in this frame (never a stale value).
    pub edges: Option<[Vec<[f64; 2]>; 2]>,
    /// Both edge curves sampled at matched sections over the measuring run, raw pixels, from the
    /// end nearest the pool (edge 1, edge 2); `None` with `edges`.
    pub curves: Option<[Vec<[f64; 2]>; 2]>,
    /// Standard uncertainty of the mean width from the edges (the fits' scatter and each
    /// edge's systematic floor), pixels; what the run leaves unseen is not in it.
    pub u_px: f64,
    /// The share of the bead's chord through the image that the measuring run covers, 0..1
    /// (glare, the pool or spatter hide the rest); 0 without a width.
    pub coverage: f64,
    /// Whether the run's first end is the pool (a bright end was seen there).
    pub pool_seen: bool,
    /// 0..1: inlier share × fit residual × edge contrast × band contrast × run length (see
    /// [`frame_confidence`]); 0 when the edges were not found.
    pub confidence: f64,
    /// (code, message): `bead_not_found`, `edge_lost`, `edges_implausible`, `low_confidence`.
    pub warnings: Vec<(&'static str, String)>,
    /// What a Rerun view would draw for this frame.
    pub debug: WidthDebug,
}

/// The tracker: the two edges carried frame to frame.
#[derive(Debug, Clone)]
pub struct WidthTracker {
    width: u32,
    height: u32,
    /// The user's seeds, one on each edge: where a seeded tracker starts, and what the bead
    /// it finds again once lost must agree with.
    seeds: Option<[V2; 2]>,
    edges: Option<[Edge; 2]>,
    /// No frame has been measured since the start or the last (re)acquisition.
    fresh: bool,
    /// The edges were found by the finder (at the start of an automatic tracker, or again
    /// near the seeds), not put at the seeds.
    from_finder: bool,
    /// The bead was found without seeds as a bright band saturated inside (the finder's last
    /// resort): its runs admit sections lit to the sensor's top, and its frames say they are
    /// not to be trusted ([`LIT_CONFIDENCE`]).
    lit: bool,
    /// Frames in a row an automatic tracker measured below [`WEAK`]: past
    /// [`REACQUIRE_AFTER`] it looks at the frame's candidates again (it may be following
    /// texture), and takes one that is not weak and scores better than its last frame did
    /// (`score`).
    weak: u32,
    score: f64,
    /// The width the last frame measured, px (`None` when it measured none): what a second
    /// look's candidate is held against ([`LOOK_AGAIN_WIDTH`]).
    width_px: Option<f64>,
    /// Keep each window's filtered image and edge map in [`WidthDebug::images`].
    capture: bool,
    /// What the last frame's measurement read (the next frames' decode region).
    reads: Reads,
}

/// Side of the coarse window, pixels (grows while an edge is lost).
const WINDOW: i32 = 128;
/// Rows the decode region reaches beyond what the last frame read, above and below: what the
/// edges and the pool move between frames (a frame that needs more is decoded whole). On the
/// Xiris footage 8 rows had 23–29 of 150 frames decoded again, 24 rows 9–14, 32 rows 8–12.
const REGION_MARGIN: usize = 24;
/// Frames with an edge lost after which a tracker looks for the bead afresh (near its seeds, if
/// it has them).
const REACQUIRE_AFTER: u32 = 3;

/// Confidence under which an automatic tracker's frame counts as weak: what it follows is
/// barely a band (texture, a tint stripe), and after [`REACQUIRE_AFTER`] such frames in a row
/// the frame's own candidates are looked at again (the frame wins over the prior).
const WEAK: f64 = 0.5 * LIT_CONFIDENCE;

/// Relative change of width past which a second look's candidate, not confident itself, is
/// not taken for the bead the tracker follows: a bead's width moves by a few per cent a frame
/// (the randomized looks' by at most 0.4 mm), and on look 403 a glow's bright extent 390 px
/// wide, held at [`LIT_CONFIDENCE`], replaced the 240 px bead being followed and stayed 10 mm
/// off for 18 frames. A confident candidate of another width is taken: the frame wins.
const LOOK_AGAIN_WIDTH: f64 = 0.3;

/// The knot spacing of the edge curves for a bead whose edges are at these landmarks: about a
/// twelfth of its width, 10 to 32 px (ripple a few millimetres long is followed, noise is not).
fn knot_for(edges: &[Edge; 2]) -> f64 {
    (0.08 * (edges[1].p - edges[0].p).norm()).clamp(10.0, 32.0)
}

/// The two edges at the user's seeds: each along the perpendicular of the line between them,
/// facing the other.
fn seed_edges([pa, pb]: [V2; 2]) -> [Edge; 2] {
    let m = (pb - pa).try_normalize(1e-9).unwrap_or(V2::new(1.0, 0.0));
    let d = perp(m);
    [Edge::at(pa, d, m, None), Edge::at(pb, d, -m, None)]
}

/// What [`WidthTracker::acquire`] found: the edges to follow, whether the band is lit to the
/// sensor's top inside, its confidence and its score (confidence × run in widths, up to
/// `confidence::RUN_WIDTHS`).
struct Acquired {
    edges: [Edge; 2],
    lit: bool,
    confidence: f64,
    score: f64,
    width_px: f64,
}

/// Share of the best candidate's score a wider band behind a seam needs to be taken instead.
const SEAM_SCORE: f64 = 0.8;

/// One of the finder's candidates, traced: its score, landmarks, width and run geometry.
struct Candidate {
    score: f64,
    confidence: f64,
    edges: [Edge; 2],
    width_px: f64,
    /// The run's middle at its pool end, when the pool was seen there.
    pool_end: Option<V2>,
    /// The run's direction, from the pool end.
    dir: V2,
    /// Each edge's line through the run's first and last points on it: (point, unit direction).
    lines: [(V2, V2); 2],
    /// Found by the finder's last resort: a bright band saturated inside.
    lit: bool,
}

impl Candidate {
    fn new(
        score: f64,
        confidence: f64,
        edges: [Edge; 2],
        width_px: f64,
        r: &run::Run,
        lit: bool,
    ) -> Self {
        let n = r.curves[0].len();
        let dir = (r.mid(n - 1) - r.mid(0))
            .try_normalize(1e-9)
            .unwrap_or(V2::new(1.0, 0.0));
        let line = |c: &[[f64; 2]]| {
            let (p, q) = (V2::new(c[0][0], c[0][1]), V2::new(c[n - 1][0], c[n - 1][1]));
            (p, (q - p).try_normalize(1e-9).unwrap_or(dir))
        };
        Self {
            score,
            confidence,
            edges,
            width_px,
            pool_end: r.pool_seen.then(|| r.mid(0)),
            dir,
            lines: [line(&r.curves[0]), line(&r.curves[1])],
            lit,
        }
    }

    /// Whether the user's two seeds lie one on each of this band's edges (their lines carried
    /// past the run, where seeds under glare are): within a sixth of the width, 8 px at least.
    fn agrees_with(&self, seeds: &[V2; 2]) -> bool {
        let tol = (self.width_px / 6.0).max(8.0);
        let off = |s: V2, (p, d): (V2, V2)| (s - p).dot(&perp(d)).abs();
        let [l0, l1] = self.lines;
        (off(seeds[0], l0) <= tol && off(seeds[1], l1) <= tol)
            || (off(seeds[0], l1) <= tol && off(seeds[1], l0) <= tol)
    }

    /// Whether this band leaves the pool `seam` runs into, the other way, and is wider by half
    /// at least: the bead behind the arc where `seam` is the joint ahead of it.
    fn follows_seam(&self, seam: &Candidate) -> bool {
        let (Some(p), Some(q)) = (self.pool_end, seam.pool_end) else {
            return false;
        };
        // The pool between them is a few bead widths long (2.3 on the Xiris footage), and the
        // two lie on one line.
        let gap = p - q;
        self.width_px >= 1.5 * seam.width_px
            && self.dir.dot(&seam.dir) <= -(15f64.to_radians().cos())
            && gap.norm() <= 4.0 * self.width_px
            && gap.dot(&perp(self.dir)).abs() <= self.width_px
    }
}

impl WidthTracker {
    /// A tracker for `width`×`height` frames; refuses seeds outside the image or on one spot.
    pub fn new(config: WidthConfig, width: u32, height: u32) -> Result<Self, VisionError> {
        if width < 32 || height < 32 || width > 16_384 || height > 16_384 {
            return Err(VisionError::InvalidParameter(format!(
                "a {width}×{height} frame cannot be measured; frames must be 32 to 16384 pixels a side"
            )));
        }
        let seeds = match config.seeds {
            None => None,
            Some([a, b]) => {
                for (i, s) in [a, b].iter().enumerate() {
                    let inside = s.iter().all(|v| v.is_finite())
                        && s[0] >= 0.0
                        && s[1] >= 0.0
                        && s[0] <= width as f64 - 1.0
                        && s[1] <= height as f64 - 1.0;
                    if !inside {
                        return Err(VisionError::InvalidParameter(format!(
                            "width seed {} [{}, {}] is outside the {width}×{height} image; click a pixel on each bead edge",
                            i + 1,
                            s[0],
                            s[1]
                        )));
                    }
                }
                let (pa, pb) = (V2::new(a[0], a[1]), V2::new(b[0], b[1]));
                let gap = (pb - pa).norm();
                if gap < 4.0 {
                    return Err(VisionError::InvalidParameter(format!(
                        "the two width seeds are {gap:.1} pixels apart; put one on each edge of the bead"
                    )));
                }
                Some([pa, pb])
            }
        };
        Ok(Self {
            width,
            height,
            seeds,
            edges: seeds.map(seed_edges),
            fresh: true,
            from_finder: false,
            lit: false,
            weak: 0,
            score: 0.0,
            width_px: None,
            capture: false,
            reads: Reads::new(height as usize),
        })
    }

    /// Keeps (or stops keeping) each window's filtered image and edge map for a debug view;
    /// off by default, as the copies cost time a stream without Rerun need not spend.
    pub fn capture_images(&mut self, on: bool) {
        self.capture = on;
    }

    /// Finds the bead without seeds: each of the finder's candidates is traced as a first frame
    /// would be, and the one with the best confidence over the longest run is taken, but for a
    /// seam: where a narrower band runs into the same pool from the other side (the joint ahead
    /// of the arc), the bead is the wider one behind it, if it scores nearly as well. The
    /// frame's dominant orientations are tried first, the sweep between them only when they
    /// give no confident candidate (it costs about eight times as much). A seeded tracker that
    /// lost the bead takes only candidates its seeds lie on ([`Candidate::agrees_with`]).
    fn acquire<P: Sample>(
        &self,
        mat: &Mat,
        view: &GreyView<P>,
        debug: &mut WidthDebug,
    ) -> Result<Option<Acquired>, VisionError> {
        let Some(finder) = find::Finder::new(mat)? else {
            return Ok(None);
        };
        let mut found: Vec<Candidate> = Vec::new();
        let passes = [
            (find::Pass::Dominant, false),
            (find::Pass::Sweep, false),
            (find::Pass::Dominant, true),
            (find::Pass::Sweep, true),
        ];
        for (pass, lit) in passes {
            if found.iter().any(|c| c.confidence >= 0.5) {
                break;
            }
            for f in finder.find(&mut debug.candidate_lines, pass, lit)? {
                if let Some(c) = self.probe(view, &f, lit) {
                    if self.seeds.is_none_or(|s| c.agrees_with(&s)) {
                        found.push(c);
                    }
                }
            }
        }
        let Some(best) = found.iter().max_by(|x, y| x.score.total_cmp(&y.score)) else {
            return Ok(None);
        };
        let bead = found
            .iter()
            .filter(|c| c.score >= SEAM_SCORE * best.score && c.follows_seam(best))
            .max_by(|x, y| x.width_px.total_cmp(&y.width_px))
            .unwrap_or(best);
        Ok(Some(Acquired {
            edges: bead.edges.clone(),
            lit: bead.lit,
            confidence: bead.confidence,
            score: bead.score,
            width_px: bead.width_px,
        }))
    }

    /// Whether a candidate found on a second look replaces what the tracker follows: a band
    /// that is no weak one itself, scores better than the last frame did and, when not
    /// confident, is within [`LOOK_AGAIN_WIDTH`] of the width followed.
    fn takes_on_a_second_look(&self, found: &Acquired) -> bool {
        let as_wide = self.width_px.is_none_or(|w| {
            found.confidence >= 0.5 || (found.width_px / w - 1.0).abs() <= LOOK_AGAIN_WIDTH
        });
        found.confidence >= WEAK && found.score > self.score && as_wide
    }

    /// One of the finder's candidates traced as a first frame would be (a `lit` one's run
    /// admitting sections saturated inside); `None` where its edges or its run are not found,
    /// or it scores nothing.
    fn probe<P: Sample>(
        &self,
        view: &GreyView<P>,
        f: &find::Found,
        lit: bool,
    ) -> Option<Candidate> {
        let m = perp(f.dir);
        let edges = [
            Edge::at(f.seeds[0], f.dir, m, Some(f.polarity)),
            Edge::at(f.seeds[1], f.dir, -m, Some(f.polarity)),
        ];
        let knot = knot_for(&edges);
        let a = refine_edge(view, &edges[0], None, knot, false, lit)?;
        let b = refine_edge(view, &edges[1], None, knot, false, lit)?;
        let admit = run::Admit { short: false, lit };
        let r = run::measuring_run(view, &a, &b, admit).ok()?;
        let j = judge(
            view,
            (&a, &b),
            &r,
            (self.width, self.height),
            self.seeds.is_some(),
        );
        (j.score > 0.0).then(|| Candidate::new(j.score, j.confidence, edges, j.width_px, &r, lit))
    }

    /// The coarse line near `e` (the PAW paper's steps), logged into `debug`.
    fn coarse_line(
        &self,
        mat: &Mat,
        e: &Edge,
        debug: &mut WidthDebug,
    ) -> Result<Option<coarse::Segment>, VisionError> {
        let prior = Prior {
            p: e.p,
            inward: e.inward,
            polarity: e.polarity,
            tol_deg: if self.fresh {
                if !self.from_finder {
                    25.0
                } else {
                    8.0
                }
            } else {
                10.0 + 5.0 * e.lost.min(2) as f64
            },
            gate_px: if self.fresh {
                12.0
            } else {
                6.0 + 4.0 * e.lost.min(4) as f64
            },
        };
        let size = (WINDOW as f64 * (1.0 + 0.5 * e.lost.min(4) as f64)) as i32;
        let c = coarse::locate(mat, &prior, size, self.capture)?;
        debug.windows.push(c.window);
        debug.images.extend(c.images);
        debug.candidate_lines.extend_from_slice(&c.candidates);
        if let Some(seg) = c.chosen {
            debug.chosen_lines.push(seg);
        }
        Ok(c.chosen)
    }

    /// One edge in this frame: along the last curve when tracking, else from the coarse line
    /// (or, when Hough finds none, from the landmark's own line).
    fn edge_in_frame<P: Sample>(
        &self,
        mat: &Mat,
        view: &GreyView<P>,
        e: &Edge,
        knot: f64,
        debug: &mut WidthDebug,
    ) -> Result<Result<EdgeCurve, String>, VisionError> {
        let tracking = !self.fresh && e.lost == 0 && e.curve.is_some();
        if tracking {
            if let Some(c) = refine_edge(view, e, None, knot, true, self.lit) {
                if implausible(e, &c, false).is_none() {
                    return Ok(Ok(c));
                }
            }
        }
        // Just found by the finder: its line is the start (its probe traced from it).
        if self.fresh && self.from_finder {
            if let Some(c) = refine_edge(view, e, None, knot, false, self.lit) {
                if implausible(e, &c, true).is_none() {
                    return Ok(Ok(c));
                }
            }
        }
        // The coarse search filters a window of the frame as an image: a partial frame has none.
        if view.partial() {
            return Err(VisionError::PartialFrame);
        }
        let seg = self.coarse_line(mat, e, debug)?;
        let trace = |lit: bool| {
            refine_edge(view, e, seg.as_ref(), knot, false, lit)
                .or_else(|| seg.and_then(|_| refine_edge(view, e, None, knot, false, lit)))
        };
        // Seeds on a bright bead lit to the sensor's top inside: its edges have saturated grey
        // beside them all along, as a glare's outline has, so where none was found otherwise
        // the seeds' word is taken that this is the band's.
        let found = trace(self.lit).or_else(|| {
            (self.seeds.is_some() && !self.lit)
                .then(|| trace(true))
                .flatten()
        });
        Ok(match found {
            None => Err(match seg {
                Some(_) => "too few sub-pixel edge points were found along the edge".into(),
                None => "no edge of the bead's orientation near its last position".into(),
            }),
            Some(c) => match implausible(e, &c, self.fresh) {
                Some(why) => Err(why),
                None => Ok(c),
            },
        })
    }

    /// Measures one raw grey frame (8-bit; colour frames are turned grey).
    pub fn measure(&mut self, grey: &Mat) -> Result<WidthFrame, VisionError> {
        self.measure_covered(grey, None)
    }

    /// Whether the next frame can be measured from part of it: the edges are being tracked
    /// (no search for the bead or for a lost edge, which filter whole windows).
    fn tracking(&self) -> bool {
        !self.fresh
            && self
                .edges
                .as_ref()
                .is_some_and(|e| e.iter().all(|e| e.lost == 0 && e.curve.is_some()))
    }

    /// The rows the next frames should decode (and, for a bead nearer vertical than horizontal,
    /// the columns): what this frame read and [`REGION_MARGIN`] around it (`Reads::region`);
    /// `None` (decode whole) unless tracking.
    pub fn region(&self) -> Option<Region> {
        if !self.tracking() {
            return None;
        }
        self.reads
            .region(self.width as usize, self.height as usize, REGION_MARGIN)
    }

    /// As [`Self::measure`], of a frame of which only `coverage` was decoded (`None`: all of
    /// it). [`VisionError::PartialFrame`], the tracker unchanged, when the measurement needs
    /// pixels it lacks: measure the whole frame then. Otherwise the result is a whole frame's.
    pub fn measure_covered(
        &mut self,
        grey: &Mat,
        coverage: Option<&DecodedPart>,
    ) -> Result<WidthFrame, VisionError> {
        if coverage.is_some() && !self.tracking() {
            return Err(VisionError::PartialFrame);
        }
        let converted = self.grey_frame(grey)?;
        let mat = converted.as_ref().unwrap_or(grey);
        let reads = std::mem::take(&mut self.reads);
        reads.clear();
        let measured = GreyView::covered(mat, coverage, Some(&reads))
            .and_then(|view| self.measure_view(mat, &view));
        self.reads = reads;
        measured
    }

    /// As [`Self::measure`], of a 16-bit frame: `grey` is its 8-bit image (for the searches that
    /// filter whole windows), `full` the same frame at its full depth as CV_32FC1 on the same
    /// 0–255 scale (`hdr::full_depth`), from which the edges are traced and the band is judged;
    /// its sensor clips at grey `clip`.
    pub fn measure_full_depth(
        &mut self,
        grey: &Mat,
        full: &Mat,
        clip: f64,
    ) -> Result<WidthFrame, VisionError> {
        let converted = self.grey_frame(grey)?;
        let mat = converted.as_ref().unwrap_or(grey);
        if (full.cols(), full.rows()) != (mat.cols(), mat.rows()) {
            return Err(VisionError::InvalidParameter(format!(
                "the full-depth frame is {}×{} but its 8-bit image {}×{}",
                full.cols(),
                full.rows(),
                mat.cols(),
                mat.rows()
            )));
        }
        let reads = std::mem::take(&mut self.reads);
        reads.clear();
        let measured = GreyView::of_float(full, clip, Some(&reads))
            .and_then(|view| self.measure_view(mat, &view));
        self.reads = reads;
        measured
    }

    /// One frame's measurement from its 8-bit image `mat` and the view the edges are read in
    /// (the same pixels, or the frame at its full depth); reads are tallied in the view's.
    /// Started from the seeds and not measured, or measured only weakly (under [`WEAK`]), the
    /// frame is searched near them at once, and what scores better is kept: under glare a
    /// seed's own edge may show the glow's gradient, not the bead's, and the trace from it the
    /// glare's round outline (held-out look 804: seeds at the pool's rows, where the glare
    /// spills past both edges; 8 frames at confidence 0 and 1.2 mm too wide, where the finder's
    /// band on the seeds is the bead).
    fn measure_view<P: Sample>(
        &mut self,
        mat: &Mat,
        view: &GreyView<P>,
    ) -> Result<WidthFrame, VisionError> {
        let from_seeds = self.seeds.is_some() && self.fresh && !self.from_finder;
        let out = self.measure_once(mat, view)?;
        if !from_seeds || (out.curves.is_some() && out.confidence >= WEAK) {
            return Ok(out);
        }
        let seeded = self.clone();
        self.edges = None;
        let again = self.measure_once(mat, view)?;
        // Nothing better near the seeds: the first answer (and its reasons) stands.
        if again.curves.is_some() && (out.curves.is_none() || self.score > seeded.score) {
            return Ok(again);
        }
        *self = seeded;
        Ok(out)
    }

    /// [`WidthTracker::measure_view`] once: from the edges carried over, or acquired afresh.
    fn measure_once<P: Sample>(
        &mut self,
        mat: &Mat,
        view: &GreyView<P>,
    ) -> Result<WidthFrame, VisionError> {
        let mut out = WidthFrame {
            edges: None,
            curves: None,
            u_px: 0.0,
            coverage: 0.0,
            pool_seen: false,
            confidence: 0.0,
            warnings: Vec::new(),
            debug: WidthDebug::default(),
        };
        // An automatic tracker that measured only weakly for a few frames looks at the frame's
        // own candidates again, and keeps what it follows only when they offer nothing.
        let look_again = self.edges.is_some() && self.weak >= REACQUIRE_AFTER;
        if look_again {
            self.weak = 0;
        }
        if self.edges.is_none() || look_again {
            match self.acquire(mat, view, &mut out.debug)? {
                Some(found) if look_again && !self.takes_on_a_second_look(&found) => {}
                Some(found) => {
                    self.edges = Some(found.edges);
                    self.fresh = true;
                    self.from_finder = true;
                    self.lit = found.lit;
                }
                // Nothing near the seeds: start from them again.
                None if self.seeds.is_some() => {
                    self.edges = self.seeds.map(seed_edges);
                    self.fresh = true;
                    self.from_finder = false;
                    self.lit = false;
                }
                None if look_again => {}
                None => {
                    out.warnings.push((
                        "bead_not_found",
                        "no band darker or brighter than both its sides, with two long parallel edges, was found; \
                         give two seeds, one on each bead edge"
                            .into(),
                    ));
                    return Ok(out);
                }
            }
        }
        let Some(prev) = self.edges.clone() else {
            return Err(VisionError::Internal(
                "the width tracker lost its state".into(),
            ));
        };
        let knot = knot_for(&prev);
        let mut fits: [Result<EdgeCurve, String>; 2] = [Err(String::new()), Err(String::new())];
        for (i, e) in prev.iter().enumerate() {
            fits[i] = self.edge_in_frame(mat, view, e, knot, &mut out.debug)?;
        }
        let mut run = None;
        if let [Ok(a), Ok(b)] = &fits {
            let apart = (b.point(b.frame.coords(prev[1].p).0)
                - a.point(a.frame.coords(prev[0].p).0))
            .dot(&a.frame.n);
            let found = if apart < 4.0 {
                Err(format!(
                    "the two edges found are {apart:.1} px apart across the bead; not a bead"
                ))
            } else {
                let admit = run::Admit {
                    short: true,
                    lit: self.seeds.is_some() || self.lit,
                };
                run::measuring_run(view, a, b, admit)
            };
            match found {
                Ok(r) => run = Some(r),
                Err(why) => {
                    out.warnings.push(("edges_implausible", why.clone()));
                    fits = [
                        Err(format!("rejected: {why}")),
                        Err(format!("rejected: {why}")),
                    ];
                }
            }
        }
        if view.reads.is_some_and(|r| r.missed()) {
            return Err(VisionError::PartialFrame);
        }
        let mut next = prev;
        for i in 0..2 {
            match &fits[i] {
                Ok(c) => {
                    let s = run
                        .as_ref()
                        .map_or(c.frame.coords(next[i].p).0, |r| r.mid_s[i]);
                    let d = c.tangent(s);
                    let mut inward = perp(d);
                    if inward.dot(&c.frame.n) < 0.0 {
                        inward = -inward;
                    }
                    let e = &mut next[i];
                    e.p = c.point(s);
                    e.d = d;
                    e.inward = inward;
                    e.polarity = Some(c.polarity);
                    e.contrast = Some(
                        e.contrast
                            .map_or(c.contrast, |v| 0.8 * v + 0.2 * c.contrast),
                    );
                    e.lost = 0;
                    e.curve = Some(c.clone());
                }
                Err(why) => {
                    let e = &mut next[i];
                    e.lost += 1;
                    e.curve = None;
                    out.warnings.push((
                        "edge_lost",
                        format!(
                            "bead edge {} was not found in this frame ({why}); the tracker searches a wider window next frame",
                            i + 1
                        ),
                    ));
                }
            }
        }
        self.score = 0.0;
        self.width_px = None;
        if let ([Ok(a), Ok(b)], Some(r)) = (&fits, run) {
            let seeded = self.seeds.is_some();
            let j = judge(view, (a, b), &r, (self.width, self.height), seeded);
            let (width_px, spread, run_px) = (j.width_px, j.spread, j.run_px);
            self.width_px = Some(width_px);
            out.coverage = j.coverage;
            out.confidence = j.confidence;
            self.score = j.score;
            out.u_px = width_u_px(a, b);
            out.edges = Some([a.points.clone(), b.points.clone()]);
            out.pool_seen = r.pool_seen;
            out.curves = Some(r.curves);
            if out.confidence < 0.5 {
                out.warnings.push((
                    "low_confidence",
                    format!(
                        "confidence {:.2}: edge points {}/{} and {}/{} on the curves, residual {:.2}/{:.2} px, \
                         edge contrast {:.0}/{:.0} grey/px, band contrast {:.0} grey, run {:.0} px, \
                         width {width_px:.1} px ± {:.0} %",
                        out.confidence, a.inliers, a.attempted, b.inliers, b.attempted, a.rms, b.rms,
                        a.contrast, b.contrast, r.band_contrast, run_px, 100.0 * spread
                    ) + &lit_note(r.lit_share, seeded)
                        + &beside_note(j.beside),
                ));
            }
            self.fresh = false;
        }
        if self.seeds.is_none() {
            self.weak = if out.confidence < WEAK {
                self.weak + 1
            } else {
                0
            };
        }
        // Lost for a few frames, a tracker looks for the bead afresh (a seeded one near its
        // seeds): the frame's evidence wins over the last curve. One that has measured nothing
        // since its start (or its last acquisition) has no curve to hold on to: the next frame.
        let after = if self.fresh { 1 } else { REACQUIRE_AFTER };
        let give_up = next.iter().any(|e| e.lost >= after);
        self.edges = if give_up { None } else { Some(next) };
        Ok(out)
    }

    /// Checks the frame; `Some` holds a converted copy when it is not already a continuous
    /// 8-bit grey Mat of the configured size (which is used as it is, without a copy).
    fn grey_frame(&self, grey: &Mat) -> Result<Option<Mat>, VisionError> {
        if grey.empty() {
            return Err(VisionError::InvalidParameter("the frame is empty".into()));
        }
        if grey.cols() != self.width as i32 || grey.rows() != self.height as i32 {
            return Err(VisionError::InvalidParameter(format!(
                "the frame is {}×{} pixels but the width tracker was started for {}×{}",
                grey.cols(),
                grey.rows(),
                self.width,
                self.height
            )));
        }
        let code = match grey.typ() {
            CV_8UC1 => None,
            CV_8UC3 => Some(imgproc::COLOR_BGR2GRAY),
            CV_8UC4 => Some(imgproc::COLOR_BGRA2GRAY),
            t => {
                return Err(VisionError::InvalidParameter(format!(
                "the frame has OpenCV type {t}; the width tracker needs 8-bit grey (or BGR) pixels"
            )))
            }
        };
        match code {
            Some(c) => {
                let mut g = Mat::default();
                imgproc::cvt_color(grey, &mut g, c, 0)?;
                Ok(Some(g))
            }
            None if grey.is_continuous() => Ok(None),
            None => Ok(Some(grey.try_clone()?)),
        }
    }
}

#[cfg(test)]
mod tests;
