//! Bead-width tracking on RAW grey frames (PAW paper IV-C, then sub-pixel edges, robust fits, tracking, confidence):
//! owns the per-frame edge points in raw pixels and the state between frames; never undistorts, never converts to mm.
//!
//! Per frame and edge: a window around the previous landmark (the seed at first), the paper's
//! smoothing → Canny → Otsu → Hough → three selection rules ([`coarse`]), then grey profiles
//! across the chosen line, gradient peaks to sub-pixel and a trimmed curve fit ([`subpix`]).
//! The inlier points go out in raw pixels; `tool_pose::width_on_plane` puts them on the work
//! surface. Without seeds the bead is found first ([`find`]).

pub mod coarse;
mod edge;
mod find;
mod subpix;

use opencv::core::{Mat, CV_8UC1, CV_8UC3, CV_8UC4};
use opencv::imgproc;
use opencv::prelude::*;

use self::coarse::Prior;
use self::edge::{fit_confidence, implausible, perp, refine_edge, Edge};
use self::subpix::{EdgeFit, GrayView, V2};
use crate::vision::VisionError;

/// How to start: two pixels, one on each bead edge (the PAW paper's two clicks); `None` finds
/// the bead automatically.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WidthConfig {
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
    /// Sub-pixel points on each edge (inliers of the robust fit), raw pixels, in seed order;
    /// `None` when an edge was not found in this frame (never a stale value).
    pub edges: Option<[Vec<[f64; 2]>; 2]>,
    /// 0..1: inlier share × expected width error × scatter × contrast × parallelism (see
    /// `fit_confidence`); 0 when the edges were not found.
    pub confidence: f64,
    /// (code, message): `bead_not_found`, `edge_lost`, `edges_implausible`, `low_confidence`.
    pub warnings: Vec<(&'static str, String)>,
    pub debug: WidthDebug,
}

/// The tracker: the two edges carried frame to frame.
#[derive(Debug, Clone)]
pub struct WidthTracker {
    width: u32,
    height: u32,
    seeded: bool,
    edges: Option<[Edge; 2]>,
    /// No frame has been measured since the start or the last (re)acquisition.
    fresh: bool,
    /// Keep each window's filtered image and edge map in [`WidthDebug::images`].
    capture: bool,
}

/// Side of the coarse window, pixels (grows while an edge is lost).
const WINDOW: i32 = 128;
/// Frames with an edge lost after which an automatic tracker looks for the bead afresh.
const REACQUIRE_AFTER: u32 = 3;

impl WidthTracker {
    /// A tracker for `width`×`height` frames; refuses seeds outside the image or on one spot.
    pub fn new(config: WidthConfig, width: u32, height: u32) -> Result<Self, VisionError> {
        if width < 32 || height < 32 || width > 16_384 || height > 16_384 {
            return Err(VisionError::InvalidParameter(format!(
                "a {width}×{height} frame cannot be measured; frames must be 32 to 16384 pixels a side"
            )));
        }
        let edges = match config.seeds {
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
                let m = (pb - pa) / gap;
                let d = perp(m);
                let edge = |p, inward| Edge {
                    p,
                    d,
                    inward,
                    polarity: None,
                    contrast: None,
                    lost: 0,
                };
                Some([edge(pa, m), edge(pb, -m)])
            }
        };
        Ok(Self {
            width,
            height,
            seeded: config.seeds.is_some(),
            edges,
            fresh: true,
            capture: false,
        })
    }

    /// Keeps (or stops keeping) each window's filtered image and edge map for a debug view;
    /// off by default, as the copies cost time a stream without Rerun need not spend.
    pub fn capture_images(&mut self, on: bool) {
        self.capture = on;
    }

    /// Measures one raw grey frame (8-bit; colour frames are turned grey).
    pub fn measure(&mut self, gray: &Mat) -> Result<WidthFrame, VisionError> {
        let converted = self.grey_frame(gray)?;
        let mat = converted.as_ref().unwrap_or(gray);
        let view = GrayView::of(mat)?;
        let mut out = WidthFrame {
            edges: None,
            confidence: 0.0,
            warnings: Vec::new(),
            debug: WidthDebug::default(),
        };
        if self.edges.is_none() {
            match find::find_bead(mat, &mut out.debug.candidate_lines)? {
                Some(f) => {
                    let m = perp(f.dir);
                    let edge = |p, inward| Edge {
                        p,
                        d: f.dir,
                        inward,
                        polarity: Some(f.polarity),
                        contrast: None,
                        lost: 0,
                    };
                    self.edges = Some([edge(f.seeds[0], m), edge(f.seeds[1], -m)]);
                    self.fresh = true;
                }
                None => {
                    out.warnings.push((
                        "bead_not_found",
                        "no pair of parallel edges bounding a band brighter or darker than both sides was found; \
                         give two seeds, one on each bead edge"
                            .into(),
                    ));
                    return Ok(out);
                }
            }
        }
        let Some(prev) = self.edges else {
            return Err(VisionError::Internal(
                "the width tracker lost its state".into(),
            ));
        };
        // The measuring section: through the middle of the two landmarks, across the bead.
        let mid = (prev[0].p + prev[1].p) / 2.0;
        let across = (prev[0].inward - prev[1].inward)
            .try_normalize(1e-9)
            .unwrap_or(prev[0].inward);
        let mut fits: [Option<(Edge, EdgeFit)>; 2] = [None, None];
        let mut reasons: [String; 2] = Default::default();
        for i in 0..2 {
            let e = prev[i];
            let prior = Prior {
                p: e.p,
                inward: e.inward,
                polarity: e.polarity,
                tol_deg: if self.fresh {
                    if self.seeded {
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
            out.debug.windows.push(c.window);
            out.debug.images.extend(c.images);
            out.debug.candidate_lines.extend_from_slice(&c.candidates);
            let Some(seg) = c.chosen else {
                reasons[i] = format!(
                    "no line of the bead's orientation in the window {:?}",
                    c.window
                );
                continue;
            };
            out.debug.chosen_lines.push(seg);
            match refine_edge(
                &view,
                &e,
                &seg,
                size as f64,
                mid,
                across,
                !self.fresh && e.lost == 0,
            ) {
                Some((ne, fit)) => match implausible(&e, &ne, &fit, self.fresh) {
                    Some(why) => reasons[i] = why,
                    None => fits[i] = Some((ne, fit)),
                },
                None => reasons[i] = "too few sub-pixel edge points agreed on a line".into(),
            }
        }
        if let [Some((a, _)), Some((b, _))] = &fits {
            let (sa, sb) = ((b.p - a.p).dot(&a.inward), (a.p - b.p).dot(&b.inward));
            let skew = a.d.perp(&b.d).abs();
            if sa < 8.0 || sb < 8.0 || skew > 20f64.to_radians().sin() {
                out.warnings.push((
                    "edges_implausible",
                    format!(
                        "the two edges found are {sa:.1} px apart or {:.1}° from parallel; not a bead",
                        skew.asin().to_degrees()
                    ),
                ));
                fits = [None, None];
                reasons = [
                    "rejected with the other edge".into(),
                    "rejected with the other edge".into(),
                ];
            }
        }
        let mut next = prev;
        for i in 0..2 {
            match &fits[i] {
                Some((e, _)) => next[i] = *e,
                None => {
                    next[i].lost += 1;
                    out.warnings.push((
                        "edge_lost",
                        format!(
                            "bead edge {} was not found in this frame ({}); the tracker searches a wider window next frame",
                            i + 1,
                            reasons[i]
                        ),
                    ));
                }
            }
        }
        if let [Some((_, fa)), Some((_, fb))] = &fits {
            let skew = next[0].d.perp(&next[1].d).abs().asin().to_degrees();
            let parallel = (1.0 - (skew - 5.0).max(0.0) / 15.0).clamp(0.0, 1.0);
            out.confidence = (fit_confidence(fa, fb) * parallel).clamp(0.0, 1.0);
            out.edges = Some([fa.points.clone(), fb.points.clone()]);
            if out.confidence < 0.5 {
                out.warnings.push((
                    "low_confidence",
                    format!(
                        "confidence {:.2}: edge points {}/{} and {}/{} inliers, residual {:.2}/{:.2} px, contrast {:.0}/{:.0} grey/px",
                        out.confidence, fa.inliers, fa.attempted, fb.inliers, fb.attempted, fa.rms, fb.rms, fa.contrast, fb.contrast
                    ),
                ));
            }
            self.fresh = false;
        }
        let give_up = !self.seeded && next.iter().any(|e| e.lost >= REACQUIRE_AFTER);
        self.edges = if give_up { None } else { Some(next) };
        Ok(out)
    }

    /// Checks the frame; `Some` holds a converted copy when it is not already a continuous
    /// 8-bit grey Mat of the configured size (which is used as it is, without a copy).
    fn grey_frame(&self, gray: &Mat) -> Result<Option<Mat>, VisionError> {
        if gray.empty() {
            return Err(VisionError::InvalidParameter("the frame is empty".into()));
        }
        if gray.cols() != self.width as i32 || gray.rows() != self.height as i32 {
            return Err(VisionError::InvalidParameter(format!(
                "the frame is {}×{} pixels but the width tracker was started for {}×{}",
                gray.cols(),
                gray.rows(),
                self.width,
                self.height
            )));
        }
        let code = match gray.typ() {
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
                imgproc::cvt_color(gray, &mut g, c, 0)?;
                Ok(Some(g))
            }
            None if gray.is_continuous() => Ok(None),
            None => Ok(Some(gray.try_clone()?)),
        }
    }
}

#[cfg(test)]
mod tests;
