//! One frame measured against a pinned model revision: the width tracker's edge curves turned into
//! a width profile on the work surface (filtered over the stream), the pose, warnings. Owns a stream's per-frame state; no I/O.

use std::time::Instant;

use nalgebra::Point2;
use opencv::core::{Mat, CV_16U};
use opencv::prelude::*;
use weldvision_api::{
    FrameHeader, MeasureRequest, Measurement, Model, PoseMeasurement, Quantity, Warning,
    WidthMeasurement,
};

use crate::depth::DepthGauge;
use crate::positioning::PositionGauge;
use crate::tool_pose::PoseError;
use crate::uncertainty::Spread;
use crate::width_filter::WidthFilter;
use crate::width_profile::{self, ProfileOptions};
use weldvision_vision::hdr;
use weldvision_vision::region::{DecodedPart, Region};
use weldvision_vision::width::{WidthConfig, WidthFrame, WidthTracker};
use weldvision_vision::VisionError;

/// The largest share of a frame's pixels decoded as a region; more is decoded whole.
const MOST_OF_A_FRAME: f64 = 0.875;

/// Why a measuring session cannot start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The request, or an image it carries, cannot be used; the message says what to change.
    #[error("{0}")]
    Invalid(String),
    /// The model revision lacks what the request needs; `message` says what, the caller adds
    /// how to give it.
    #[error("{message}")]
    Lacks {
        /// What the revision lacks.
        lack: Lack,
        /// The model's id.
        model_id: String,
        /// What is missing and what needed it.
        message: String,
    },
}

/// What a model revision can lack for a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lack {
    /// The camera's pose on the tool.
    Pose,
    /// The laser's light plane.
    LightPlane,
    /// The positioning scale.
    Scale,
}

impl StartError {
    fn lacks(lack: Lack, model: &Model, message: String) -> Self {
        Self::Lacks {
            lack,
            model_id: model.id.clone(),
            message,
        }
    }
}

/// Decodes a base64 image file sent in a start message (`field` names it in errors).
fn decode_base64_image(field: &str, text: &str) -> Result<Mat, StartError> {
    use base64::Engine;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(text.trim())
        .map_err(|e| {
            StartError::Invalid(format!(
                "{field} is not base64 ({e}); send the image file's bytes base64-encoded"
            ))
        })?;
    weldvision_vision::decode::decode_grey(
        field,
        &bytes,
        &weldvision_vision::decode::DecodeLimits::default(),
    )
    .map_err(|e| StartError::Invalid(format!("{field}: {e}")))
}

/// Decodes the base64 reference-line image and checks it is the model's size.
fn reference_image(text: &str, model: &Model) -> Result<Mat, StartError> {
    let grey = decode_base64_image("depth.reference", text)?;
    let size = model.image_size;
    if grey.cols() as u32 != size.width || grey.rows() as u32 != size.height {
        return Err(StartError::Invalid(format!(
            "depth.reference is {}×{} but model {} takes {}×{} images",
            grey.cols(),
            grey.rows(),
            model.id,
            size.width,
            size.height
        )));
    }
    Ok(grey)
}

/// What a debug view draws of one frame beyond its measurement.
#[derive(Debug, Default)]
pub struct FrameTrace {
    /// The width tracker's windows, lines, images and raw edge points.
    pub width: Option<WidthFrame>,
    /// Every edge point on the work surface, nozzle frame, mm (models with a pose).
    pub edge_points_nozzle_mm: Option<[Vec<[f64; 3]>; 2]>,
    /// The laser stripe's centres (depth).
    pub stripe: Option<weldvision_vision::laser::StripeFound>,
    /// The blobs and the chosen target (position).
    pub position: Option<crate::positioning::PositionTrace>,
}

/// A model revision and the trackers that follow one stream of frames through it.
pub struct Measurer {
    /// The model revision the frames are measured against.
    pub model: Model,
    request: MeasureRequest,
    width: Option<WidthGauge>,
    depth: Option<DepthGauge>,
    position: Option<PositionGauge>,
    /// The model's hand-eye result, for answers in the robot's base frame.
    base: Option<crate::base_frame::BaseFrame>,
}

impl Measurer {
    /// Checks the request against the model and sets up the trackers.
    pub fn new(model: Model, request: MeasureRequest) -> Result<Self, StartError> {
        if request.measure.is_empty() {
            return Err(StartError::Invalid(
                "measure is empty; ask for at least one of \"width\", \"depth\", \"pose\", \"position\"".into(),
            ));
        }
        if request.measure.contains(&Quantity::Pose) && model.pose.is_none() {
            return Err(StartError::lacks(
                Lack::Pose,
                &model,
                "pose was asked for but the model has no pose yet".into(),
            ));
        }
        let width = if request.measure.contains(&Quantity::Width) {
            Some(WidthGauge::new(&model, request.width.as_ref())?)
        } else {
            None
        };
        let reference = request.depth.as_ref().and_then(|d| d.reference.as_deref());
        let depth = if request.measure.contains(&Quantity::Depth) {
            if model.pose.is_none() {
                return Err(StartError::lacks(
                    Lack::Pose,
                    &model,
                    "depth needs the camera's pose, and the model has none".into(),
                ));
            }
            if model.laser_plane.is_none() {
                return Err(StartError::lacks(
                    Lack::LightPlane,
                    &model,
                    "depth needs the laser's light plane, and the model has none".into(),
                ));
            }
            let mut gauge = DepthGauge::new(&model).map_err(StartError::Invalid)?;
            if let Some(text) = reference {
                let grey = reference_image(text, &model)?;
                gauge.set_reference(&grey).map_err(StartError::Invalid)?;
            }
            Some(gauge)
        } else {
            if reference.is_some() {
                return Err(StartError::Invalid(
                    "depth.reference was sent but depth is not measured; add \"depth\" to measure or leave the reference out".into(),
                ));
            }
            None
        };
        let position = if request.measure.contains(&Quantity::Position) {
            if model.scale.is_none() {
                return Err(StartError::lacks(
                    Lack::Scale,
                    &model,
                    "position needs a taught scale (this revision has none)".into(),
                ));
            }
            let Some(p) = request.position.clone() else {
                return Err(StartError::Invalid(
                    "position needs its options: add \"position\":{\"target\":\"largest\",\"z_mm\":300.0} (z_mm: the preset robot z)".into(),
                ));
            };
            let template = match p.template.as_deref() {
                Some(text) => Some(decode_base64_image("position.template", text)?),
                None => None,
            };
            Some(PositionGauge::new(&model, p, template).map_err(StartError::Invalid)?)
        } else {
            None
        };
        Ok(Self {
            base: crate::base_frame::BaseFrame::of(&model),
            model,
            request,
            width,
            depth,
            position,
        })
    }

    /// The request the session was started with.
    pub fn request(&self) -> &MeasureRequest {
        &self.request
    }

    /// Makes every [`FrameTrace`] carry the width windows' filtered images and edge maps.
    pub fn trace_images(&mut self, on: bool) {
        if let Some(g) = self.width.as_mut() {
            g.tracker.capture_images(on);
        }
    }

    /// The rows and columns of the next frames that are measured, when that is less than the
    /// whole frame: the width tracker's (while it tracks) and the depth gauge's stripe window
    /// together. Position picks the largest mark anywhere in the frame, so it reads all of it.
    pub fn region(&self) -> Option<Region> {
        if self.position.is_some() {
            return None;
        }
        let width = match &self.width {
            Some(g) => Some(g.tracker.region()?),
            None => None,
        };
        let depth = match &self.depth {
            Some(g) => Some(g.region()?),
            None => None,
        };
        // A region of nearly the whole frame is decoded whole: it saves less than the whole
        // decode more that a miss costs (misses redo 6–9 % of the real Xiris frames).
        match (width, depth) {
            (Some(w), Some(d)) => Some(w.union(d)),
            (w, d) => w.or_else(|| d.cloned()),
        }
        .filter(|r| r.share(self.model.image_size.width) <= MOST_OF_A_FRAME)
    }

    /// Whether a partial decode holds what depth and position read (the width tracker checks
    /// its own reads as it makes them).
    fn covered_by(&self, coverage: &DecodedPart) -> bool {
        self.position.is_none() && self.depth.as_ref().is_none_or(|g| g.covered_by(coverage))
    }

    /// Measures one decoded grey frame (already checked to be the model's size): 8-bit, or a
    /// 16-bit frame (CV_16UC1, 12–16 significant bits) whose width is measured at its full depth
    /// and whose depth and position read its 8-bit image at its scene's gain (`hdr`).
    pub fn measure(
        &mut self,
        seq: u64,
        grey: &Mat,
        header: Option<&FrameHeader>,
        arrived: Instant,
    ) -> Result<(Measurement, FrameTrace), VisionError> {
        self.measure_covered(seq, grey, None, header, arrived)
    }

    /// As [`Self::measure`], of a frame of which only `coverage` was decoded (`None`: all);
    /// [`VisionError::PartialFrame`], nothing changed, when that is not enough: measure the
    /// whole frame then.
    pub fn measure_covered(
        &mut self,
        seq: u64,
        grey: &Mat,
        coverage: Option<&DecodedPart>,
        header: Option<&FrameHeader>,
        arrived: Instant,
    ) -> Result<(Measurement, FrameTrace), VisionError> {
        if coverage.is_some_and(|c| !self.covered_by(c)) {
            return Err(VisionError::PartialFrame);
        }
        // A 16-bit frame: its edges are traced at full depth, the rest reads its 8-bit image.
        let deep = if grey.depth() == CV_16U {
            let e = hdr::exposure(grey)?;
            Some((
                hdr::eight_bit(grey, &e)?,
                hdr::full_depth(grey, &e)?,
                e.clip,
            ))
        } else {
            None
        };
        let grey = deep.as_ref().map_or(grey, |d| &d.0);
        let mut warnings = Vec::new();
        let mut width_out = None;
        let mut trace = FrameTrace::default();
        if let Some(gauge) = self.width.as_mut() {
            let frame = match &deep {
                Some((eight, full, clip)) => {
                    gauge.tracker.measure_full_depth(eight, full, *clip)?
                }
                None => gauge.tracker.measure_covered(grey, coverage)?,
            };
            for (code, message) in &frame.warnings {
                warnings.push(Warning::new(code, message.clone()));
            }
            let (w, points) = gauge.width_of(&self.model, &frame, &mut warnings);
            width_out = Some(w);
            trace.edge_points_nozzle_mm = points;
            trace.width = Some(frame);
        }
        let depth = match &self.depth {
            None => None,
            Some(gauge) => {
                let frame = gauge.measure(grey)?;
                for (code, message) in &frame.warnings {
                    warnings.push(Warning::new(code, message.clone()));
                }
                trace.stripe = Some(frame.stripe);
                Some(frame.depth)
            }
        };
        let position = match &self.position {
            None => None,
            Some(gauge) => {
                let (p, t) = gauge.measure(grey, header, &mut warnings)?;
                trace.position = Some(t);
                Some(p)
            }
        };
        let pose = self.request.measure.contains(&Quantity::Pose).then(|| {
            self.model.pose.as_ref().map(|p| {
                let camera_in_machine_mm = header.and_then(|h| h.cnc).map(|cnc| {
                    // The nozzle axes are the machine axes: the camera sits at cnc + t_NC.
                    [cnc[0] + p.t_nc[0], cnc[1] + p.t_nc[1], cnc[2] + p.t_nc[2]]
                });
                PoseMeasurement {
                    t_nc: p.t_nc,
                    R_nc: p.R_nc,
                    camera_in_machine_mm,
                    camera_in_base: None,
                }
            })
        });
        let mut m = Measurement {
            seq,
            width: width_out,
            pose,
            depth,
            position,
            latency_ms: 0.0,
            warnings,
        };
        crate::base_frame::add_base_frame(&mut m, header, self.base.as_ref());
        m.latency_ms = arrived.elapsed().as_secs_f64() * 1e3;
        Ok((m, trace))
    }
}

/// The width of one stream: the tracker, where the sections go, and the filters over frames.
struct WidthGauge {
    tracker: WidthTracker,
    sections: ProfileOptions,
    filter_px: WidthFilter,
    filter_mm: WidthFilter,
    /// The model's camera and pose moved by their covariance, for the width's uncertainty.
    spread: Option<Spread>,
}

/// Checks one measuring-section option: a finite length in millimetres within `range`.
fn section_option(
    name: &str,
    v: Option<f64>,
    range: (f64, f64),
) -> Result<Option<f64>, StartError> {
    match v {
        Some(x) if !(x.is_finite() && x >= range.0 && x <= range.1) => {
            Err(StartError::Invalid(format!(
                "width.{name} is {x}; give a length on the work surface from {} to {} mm",
                range.0, range.1
            )))
        }
        other => Ok(other),
    }
}

impl WidthGauge {
    /// The calibration's and the pose's part of the mean width's uncertainty: their error scales
    /// every section alike, so it is the middle section's, in proportion to the mean.
    fn calibration_u_mm(&self, mid: &weldvision_api::WidthSection, mean_mm: Option<f64>) -> f64 {
        let (Some(spread), Some(local), Some(mean)) = (self.spread.as_ref(), mid.mm, mean_mm)
        else {
            return 0.0;
        };
        let [a, b] = mid.edges_px;
        spread
            .distance_u_mm(Point2::new(a[0], a[1]), Point2::new(b[0], b[1]))
            .map_or(0.0, |u| u * mean / local.max(1e-9))
    }

    fn new(
        model: &Model,
        request: Option<&weldvision_api::WidthRequest>,
    ) -> Result<Self, StartError> {
        let seeds = request.and_then(|w| w.seeds);
        let size = model.image_size;
        let tracker = WidthTracker::new(WidthConfig { seeds }, size.width, size.height)
            .map_err(|e| StartError::Invalid(e.to_string()))?;
        let length = section_option(
            "length_mm",
            request.and_then(|w| w.length_mm),
            (0.1, 10_000.0),
        )?;
        let step = section_option("step_mm", request.and_then(|w| w.step_mm), (0.02, 100.0))?;
        if model.pose.is_none() && (length.is_some() || step.is_some()) {
            return Err(StartError::lacks(
                Lack::Pose,
                model,
                "width.length_mm and width.step_mm are lengths on the work surface, and the model \
                 has no pose; leave them out (sections every 10 px) or set the pose"
                    .into(),
            ));
        }
        let defaults = ProfileOptions::default();
        let sections = ProfileOptions {
            length_mm: length,
            step_mm: step.unwrap_or(defaults.step_mm),
            ..defaults
        };
        Ok(Self {
            tracker,
            sections,
            // A bead's mean width wanders with the weld: up to ~0.3 px (≈ 8 µm at the PAW
            // scale) per frame² of acceleration; a frame's mean is not better than ~0.5 px
            // (ripple passing, the pool's edge) whatever its fit says.
            filter_px: WidthFilter::new(0.3, 0.5),
            filter_mm: WidthFilter::new(0.008, 0.012),
            spread: Spread::of(model),
        })
    }

    /// The width message of a frame (pixels always, millimetres when the model has a pose) and
    /// every sampled edge point on the work surface.
    fn width_of(
        &mut self,
        model: &Model,
        frame: &WidthFrame,
        warnings: &mut Vec<Warning>,
    ) -> (Option<WidthMeasurement>, Option<EdgePoints3>) {
        let Some(curves) = frame.curves.as_ref() else {
            self.filter_px.lost();
            self.filter_mm.lost();
            return (None, None);
        };
        let p = match width_profile::profile(model, curves, &self.sections) {
            Ok(p) => p,
            Err(
                e @ (PoseError::RayMissed { .. }
                | PoseError::Invalid(_)
                | PoseError::NoPose(_)
                | PoseError::Vision(_)),
            ) => {
                self.filter_px.lost();
                self.filter_mm.lost();
                warnings.push(Warning::new(
                    "width_not_on_plane",
                    format!("the bead edges could not be put on the work surface: {e}"),
                ));
                return (None, None);
            }
        };
        if model.pose.is_none() {
            warnings.push(Warning::new(
                "no_pose",
                "the model has no pose, so the width is in pixels only; set the camera's pose on the tool to measure in mm",
            ));
        }
        // What the run leaves unseen, on the work surface when there is one (in the image a
        // perspective trend along the bead is no uncertainty of its width).
        let px: Vec<f64> = p.sections.iter().map(|s| s.px).collect();
        let unseen_px = width_profile::unseen_u(&px, self.sections.step_px, frame.coverage);
        let fpx = self
            .filter_px
            .update(p.mean_px, frame.u_px.hypot(unseen_px));
        let mm_per_px = p.mm.map(|s| s.mean / p.mean_px.max(1e-9));
        let mid = p.sections.len() / 2;
        let mm: Vec<f64> = p.sections.iter().filter_map(|s| s.mm).collect();
        let unseen_mm = width_profile::unseen_u(&mm, self.sections.step_mm, frame.coverage);
        let u_mm = mm_per_px.map(|k| {
            let edges = k * frame.u_px;
            (edges.powi(2)
                + unseen_mm.powi(2)
                + self
                    .calibration_u_mm(&p.sections[mid], p.mm.map(|s| s.mean))
                    .powi(2))
            .sqrt()
        });
        let fmm = match (p.mm, u_mm) {
            (Some(s), Some(u)) => self.filter_mm.update(s.mean, u).value,
            _ => None,
        };
        // Agreement with the filter: a width far from the prediction is doubtful.
        let agree = 1.0 / (1.0 + ((fpx.z.abs() - 2.0).max(0.0) / 3.0).powi(2));
        let confidence = (frame.confidence * agree).clamp(0.0, 1.0);
        if confidence < 0.5 && frame.confidence >= 0.5 {
            warnings.push(Warning::new(
                "low_confidence",
                format!(
                    "confidence {confidence:.2}: the width is {:.1} standard deviations from the filter's prediction",
                    fpx.z.abs()
                ),
            ));
        }
        let w = WidthMeasurement {
            mm: p.mm.map(|s| s.mean),
            u_mm,
            min_mm: p.mm.map(|s| s.min),
            max_mm: p.mm.map(|s| s.max),
            ripple_mm: p.mm.map(|s| s.ripple),
            filtered_mm: fmm,
            px: p.mean_px,
            min_px: p.min_px,
            max_px: p.max_px,
            ripple_px: p.ripple_px,
            filtered_px: fpx.value,
            edges_px: p.sections[mid].edges_px,
            edges_nozzle_mm: p.landmarks_nozzle_mm,
            edges_base_mm: None,
            confidence,
            profile: p.sections,
        };
        (Some(w), p.points_nozzle_mm)
    }
}

type EdgePoints3 = [Vec<[f64; 3]>; 2];
