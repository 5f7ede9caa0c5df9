//! One frame measured against a pinned model revision: the width tracker's edges turned into
//! millimetres on the work surface, the pose, warnings. Owns a stream's per-frame state; no I/O.

use std::time::Instant;

use opencv::core::Mat;
use opencv::prelude::*;
use weldvision_api::{
    FrameHeader, MeasureRequest, Measurement, Model, PoseMeasurement, Quantity, Warning,
    WidthMeasurement,
};

use crate::depth::DepthGauge;
use crate::positioning::PositionGauge;
use crate::tool_pose::{self, PoseError};
use crate::vision::width::{WidthConfig, WidthFrame, WidthTracker};
use crate::vision::VisionError;

/// Why a measuring session cannot start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("{0}")]
    Invalid(String),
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
    crate::vision::decode::decode_gray(
        field,
        &bytes,
        &crate::vision::decode::DecodeLimits::default(),
    )
    .map_err(|e| StartError::Invalid(format!("{field}: {e}")))
}

/// Decodes the base64 reference-line image and checks it is the model's size.
fn reference_image(text: &str, model: &Model) -> Result<Mat, StartError> {
    let gray = decode_base64_image("depth.reference", text)?;
    let size = model.image_size;
    if gray.cols() as u32 != size.width || gray.rows() as u32 != size.height {
        return Err(StartError::Invalid(format!(
            "depth.reference is {}×{} but model {} takes {}×{} images",
            gray.cols(),
            gray.rows(),
            model.id,
            size.width,
            size.height
        )));
    }
    Ok(gray)
}

/// What a debug view draws of one frame beyond its measurement.
#[derive(Debug, Default)]
pub struct FrameTrace {
    /// The width tracker's windows, lines, images and raw edge points.
    pub width: Option<WidthFrame>,
    /// Every edge point on the work surface, nozzle frame, mm (models with a pose).
    pub edge_points_nozzle_mm: Option<[Vec<[f64; 3]>; 2]>,
    /// The laser stripe's centres (depth).
    pub stripe: Option<crate::vision::laser::StripeFound>,
    /// The blobs and the chosen target (position).
    pub position: Option<crate::positioning::PositionTrace>,
}

/// A model revision and the trackers that follow one stream of frames through it.
pub struct Measurer {
    pub model: Model,
    request: MeasureRequest,
    width: Option<WidthTracker>,
    depth: Option<DepthGauge>,
    position: Option<PositionGauge>,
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
            return Err(StartError::Invalid(format!(
                "pose was asked for but model {} has no pose yet; set it with POST /v1/models/{}/extrinsics",
                model.id, model.id
            )));
        }
        let width = if request.measure.contains(&Quantity::Width) {
            let seeds = request.width.as_ref().and_then(|w| w.seeds);
            let size = model.image_size;
            Some(
                WidthTracker::new(WidthConfig { seeds }, size.width, size.height)
                    .map_err(|e| StartError::Invalid(e.to_string()))?,
            )
        } else {
            None
        };
        let reference = request.depth.as_ref().and_then(|d| d.reference.as_deref());
        let depth = if request.measure.contains(&Quantity::Depth) {
            let mut gauge = DepthGauge::new(&model).map_err(StartError::Invalid)?;
            if let Some(text) = reference {
                let gray = reference_image(text, &model)?;
                gauge.set_reference(&gray).map_err(StartError::Invalid)?;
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
            model,
            request,
            width,
            depth,
            position,
        })
    }

    pub fn request(&self) -> &MeasureRequest {
        &self.request
    }

    /// Makes every [`FrameTrace`] carry the width windows' filtered images and edge maps.
    pub fn trace_images(&mut self, on: bool) {
        if let Some(t) = self.width.as_mut() {
            t.capture_images(on);
        }
    }

    /// Measures one decoded grey frame (already checked to be the model's size).
    pub fn measure(
        &mut self,
        seq: u64,
        gray: &Mat,
        header: Option<&FrameHeader>,
        arrived: Instant,
    ) -> Result<(Measurement, FrameTrace), VisionError> {
        let mut warnings = Vec::new();
        let mut width_out = None;
        let mut trace = FrameTrace::default();
        if let Some(tracker) = self.width.as_mut() {
            let frame = tracker.measure(gray)?;
            for (code, message) in &frame.warnings {
                warnings.push(Warning::new(code, message.clone()));
            }
            let (w, points) = width_of(&self.model, &frame, &mut warnings);
            width_out = Some(w);
            trace.edge_points_nozzle_mm = points;
            trace.width = Some(frame);
        }
        let depth = match &self.depth {
            None => None,
            Some(gauge) => {
                let frame = gauge.measure(gray)?;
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
                let (p, t) = gauge.measure(gray, header, &mut warnings)?;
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
                }
            })
        });
        Ok((
            Measurement {
                seq,
                width: width_out,
                pose,
                depth,
                position,
                latency_ms: arrived.elapsed().as_secs_f64() * 1e3,
                warnings,
            },
            trace,
        ))
    }
}

/// The width message of a frame (pixels always, millimetres when the model has a pose) and the
/// edge points on the work surface.
type EdgePoints3 = [Vec<[f64; 3]>; 2];
fn width_of(
    model: &Model,
    frame: &WidthFrame,
    warnings: &mut Vec<Warning>,
) -> (Option<WidthMeasurement>, Option<EdgePoints3>) {
    let Some([a, b]) = frame.edges.as_ref() else {
        return (None, None);
    };
    let mean = |e: &[[f64; 2]]| {
        let n = e.len().max(1) as f64;
        e.iter()
            .fold([0.0, 0.0], |s, p| [s[0] + p[0] / n, s[1] + p[1] / n])
    };
    let (ma, mb) = (mean(a), mean(b));
    let px = ((mb[0] - ma[0]).powi(2) + (mb[1] - ma[1]).powi(2)).sqrt();
    if model.pose.is_none() {
        warnings.push(Warning::new(
            "no_pose",
            "the model has no pose, so the width is in pixels only; set the pose with POST /v1/models/{id}/extrinsics",
        ));
        let w = WidthMeasurement {
            mm: None,
            px,
            edges_px: [ma, mb],
            edges_nozzle_mm: None,
            confidence: frame.confidence,
        };
        return (Some(w), None);
    }
    match tool_pose::width_on_plane(model, a, b) {
        Ok(w) => {
            let px = ((w.edges_px[1][0] - w.edges_px[0][0]).powi(2)
                + (w.edges_px[1][1] - w.edges_px[0][1]).powi(2))
            .sqrt();
            let out = WidthMeasurement {
                mm: Some(w.mm),
                px,
                edges_px: w.edges_px,
                edges_nozzle_mm: Some(w.edges_nozzle_mm),
                confidence: frame.confidence,
            };
            (Some(out), Some(w.points_nozzle_mm))
        }
        Err(
            e @ (PoseError::RayMissed { .. }
            | PoseError::Invalid(_)
            | PoseError::NoPose(_)
            | PoseError::Vision(_)),
        ) => {
            warnings.push(Warning::new(
                "width_not_on_plane",
                format!("the bead edges could not be put on the work surface: {e}"),
            ));
            (None, None)
        }
    }
}
