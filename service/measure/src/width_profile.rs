//! The width profile of one frame: the tracker's two edge curves (raw pixels, pool end first) put on the work surface
//! through the pose (or kept in pixels without one), measuring sections across the bead's axis every step over the
//! measuring length, and the local widths' mean, min, max and ripple. Pure apart from the model's projection.

use nalgebra::{Matrix2, Vector2};
use weldvision_api::{Model, ProjectRequest, WidthSection};

use crate::tool_pose::{self, PoseError};

type V2 = Vector2<f64>;

/// Where the sections go.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileOptions {
    /// Measuring length from the section nearest the pool, mm (`None`: all of the run).
    pub length_mm: Option<f64>,
    /// Section spacing on the work surface, mm.
    pub step_mm: f64,
    /// Section spacing in the image when the model has no pose, pixels.
    pub step_px: f64,
}

/// The documented defaults: every 0.5 mm (10 px without a pose) over the whole visible bead.
impl Default for ProfileOptions {
    fn default() -> Self {
        Self {
            length_mm: None,
            step_mm: 0.5,
            step_px: 10.0,
        }
    }
}

/// A frame's profile: the sections and their statistics (mm fields `None` without a pose).
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// The measuring sections, in order from the pool end.
    pub sections: Vec<WidthSection>,
    /// Mean of the sections' widths in the image, px.
    pub mean_px: f64,
    /// Smallest section width in the image, px.
    pub min_px: f64,
    /// Largest section width in the image, px.
    pub max_px: f64,
    /// Standard deviation of the section widths in the image, px.
    pub ripple_px: f64,
    /// The section widths' statistics on the work surface, mm (`None` without a pose).
    pub mm: Option<Stats>,
    /// The middle section's two edge points on the work surface, nozzle frame, mm.
    pub landmarks_nozzle_mm: Option<[[f64; 3]; 2]>,
    /// Every sampled edge point on the work surface, nozzle frame, mm (for a 3-D debug view).
    pub points_nozzle_mm: Option<[Vec<[f64; 3]>; 2]>,
}

/// Mean, smallest, largest and standard deviation of the local widths.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// Mean of the local widths.
    pub mean: f64,
    /// Smallest local width.
    pub min: f64,
    /// Largest local width.
    pub max: f64,
    /// Standard deviation of the local widths (population, divided by n).
    pub ripple: f64,
}

fn stats(v: &[f64]) -> Option<Stats> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    Some(Stats {
        mean,
        min: v.iter().cloned().fold(f64::INFINITY, f64::min),
        max: v.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        ripple: var.sqrt(),
    })
}

/// One edge in the axis frame: (along, across, index into the polyline) sorted by along.
struct Along {
    a: Vec<f64>,
    t: Vec<f64>,
}

impl Along {
    fn of(points: &[V2], c: V2, axis: V2, normal: V2) -> Self {
        let mut v: Vec<(f64, f64)> = points
            .iter()
            .map(|p| ((p - c).dot(&axis), (p - c).dot(&normal)))
            .collect();
        v.sort_by(|x, y| x.0.total_cmp(&y.0));
        v.dedup_by(|x, y| (x.0 - y.0).abs() < 1e-9);
        Self {
            a: v.iter().map(|x| x.0).collect(),
            t: v.iter().map(|x| x.1).collect(),
        }
    }

    /// Linear interpolation of `t` at `a`; `None` outside the edge's stretch.
    fn at(&self, a: f64) -> Option<f64> {
        let i = self.a.partition_point(|&x| x < a);
        if i == 0 {
            return (self.a.first().is_some_and(|&x| (x - a).abs() < 1e-9)).then(|| self.t[0]);
        }
        if i >= self.a.len() {
            return None;
        }
        let f = (a - self.a[i - 1]) / (self.a[i] - self.a[i - 1]);
        Some(self.t[i - 1] + f * (self.t[i] - self.t[i - 1]))
    }
}

/// How much a bead's local width varies along it, as a share of its width, where a run is too
/// short to show it (fewer than 4 sections): the Xiris bead's reference columns vary by 2.4 %
/// (median standard deviation over a frame's columns, `tests/reference/xiris_reference.json`),
/// the randomized looks' local widths by 1.1-1.6 % (look 513 of the held-out set 501-520,
/// where 1-3 sections of a 2.4 mm bead were measured and erred by up to 0.14 mm).
pub const ALONG_SD_SHARE: f64 = 0.025;

/// The sampling part of a mean width's uncertainty: the run is `coverage` of the bead in view
/// and the width varies along it, so the mean of the rest may differ. The standard error of
/// the mean of `widths` (local widths at equal steps, in order along the bead) from blocks a
/// third of the mean width long (ripple shorter than a block averages out, a trend along the
/// bead does not), times √(1 − coverage). `step` is the sections' spacing in the widths' unit.
/// A run of fewer than 4 sections is one block: the larger of its sections' own scatter and
/// [`ALONG_SD_SHARE`] of its mean width stands for the variation it cannot show.
pub fn unseen_u(widths: &[f64], step: f64, coverage: f64) -> f64 {
    let n = widths.len();
    if n == 0 || step.is_nan() || step <= 0.0 {
        return 0.0;
    }
    let unseen = (1.0 - coverage.clamp(0.0, 1.0)).sqrt();
    let mean = widths.iter().sum::<f64>() / n as f64;
    if n < 4 {
        let sd = (widths.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        return sd.max(ALONG_SD_SHARE * mean.abs()) * unseen;
    }
    let per_block = ((mean / 3.0 / step).round() as usize).clamp(2, n / 2);
    let blocks = n / per_block;
    let means: Vec<f64> = (0..blocks)
        .map(|k| {
            widths[k * per_block..(k + 1) * per_block]
                .iter()
                .sum::<f64>()
                / per_block as f64
        })
        .collect();
    let m = means.iter().sum::<f64>() / blocks as f64;
    let var = means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (blocks - 1) as f64;
    (var / blocks as f64).sqrt() * unseen
}

/// Centroid and unit direction of the total-least-squares line through the points.
fn principal_axis(points: &[V2]) -> Option<(V2, V2)> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let c = points.iter().sum::<V2>() / n;
    let mut cov = Matrix2::zeros();
    for p in points {
        let q = p - c;
        cov += q * q.transpose();
    }
    let e = cov.symmetric_eigen();
    let k = if e.eigenvalues[0] >= e.eigenvalues[1] {
        0
    } else {
        1
    };
    let d = V2::new(e.eigenvectors[(0, k)], e.eigenvectors[(1, k)]);
    d.try_normalize(1e-12).map(|d| (c, d))
}

/// Sections across two edges given as matched points in a metric frame (`metric`: mm on the work
/// surface, or pixels) and in pixels: the axis is the bead's direction through all the points,
/// oriented from the pool end; sections every `step` over `length` from the first common one.
/// Returns (along, width) in the metric frame and each section's two pixel points.
#[allow(clippy::type_complexity)]
fn sections(
    metric: [&[V2]; 2],
    pixels: [&[V2]; 2],
    step: f64,
    length: Option<f64>,
) -> Option<Vec<(f64, f64, [V2; 2], [V2; 2])>> {
    // The axis: each edge's own direction (never the pooled points', which on a run shorter
    // than the bead is wide would point across it), turned from the pool end, averaged.
    let mut axis = V2::zeros();
    for m in metric {
        let (_, mut d) = principal_axis(m)?;
        let (first, last) = (m.first()?, m.last()?);
        if d.dot(&(last - first)) < 0.0 {
            d = -d;
        }
        axis += d;
    }
    let axis = axis.try_normalize(1e-12)?;
    let all = metric[0].len() + metric[1].len();
    let c = metric[0].iter().chain(metric[1]).sum::<V2>() / all as f64;
    let normal = V2::new(-axis.y, axis.x);
    let e = [0, 1].map(|i| Along::of(metric[i], c, axis, normal));
    // The same edges in pixels, indexed alike (sorted by the metric along-coordinate).
    let px = [0, 1].map(|i| {
        let mut v: Vec<(f64, V2)> = metric[i]
            .iter()
            .zip(pixels[i])
            .map(|(m, p)| ((m - c).dot(&axis), *p))
            .collect();
        v.sort_by(|x, y| x.0.total_cmp(&y.0));
        v.dedup_by(|x, y| (x.0 - y.0).abs() < 1e-9);
        v
    });
    let px_at = |i: usize, a: f64| -> Option<V2> {
        let v = &px[i];
        let j = v.partition_point(|x| x.0 < a);
        if j == 0 {
            return v.first().filter(|x| (x.0 - a).abs() < 1e-9).map(|x| x.1);
        }
        let (p, q) = (v.get(j - 1)?, v.get(j)?);
        let f = (a - p.0) / (q.0 - p.0);
        Some(p.1 + (q.1 - p.1) * f)
    };
    let lo = e[0].a.first()?.max(*e[1].a.first()?);
    let hi = e[0].a.last()?.min(*e[1].a.last()?);
    if hi.is_nan() || lo.is_nan() || hi <= lo || step.is_nan() || step <= 0.0 {
        return None;
    }
    let hi = length.map_or(hi, |l| hi.min(lo + l));
    let n = ((hi - lo) / step + 1e-9).floor() as usize + 1;
    let mut out = Vec::with_capacity(n);
    for k in 0..n.min(100_000) {
        let a = lo + step * k as f64;
        let (Some(ta), Some(tb), Some(pa), Some(pb)) =
            (e[0].at(a), e[1].at(a), px_at(0, a), px_at(1, a))
        else {
            continue;
        };
        out.push((
            a - lo,
            (tb - ta).abs(),
            [c + axis * a + normal * ta, c + axis * a + normal * tb],
            [pa, pb],
        ));
    }
    (!out.is_empty()).then_some(out)
}

fn v2(p: &[f64; 2]) -> V2 {
    V2::new(p[0], p[1])
}

/// The profile of one frame's edge curves (raw pixels, pool end first, matched points).
pub fn profile(
    model: &Model,
    curves: &[Vec<[f64; 2]>; 2],
    opts: &ProfileOptions,
) -> Result<Profile, PoseError> {
    let px: [Vec<V2>; 2] = [0, 1].map(|i| curves[i].iter().map(v2).collect());
    if px.iter().any(|c| c.len() < 2) {
        return Err(PoseError::Invalid(
            "each bead edge needs at least two points".into(),
        ));
    }
    let none = || PoseError::Invalid("the two bead edges share no measuring section".into());
    let (rows, nozzle) = match model.pose {
        None => (
            sections([&px[0], &px[1]], [&px[0], &px[1]], opts.step_px, None).ok_or_else(none)?,
            None,
        ),
        Some(_) => {
            let on_plane = |c: &[[f64; 2]]| {
                tool_pose::project_through(
                    model,
                    &ProjectRequest {
                        pixels: c.to_vec(),
                        plane: None,
                        robot: None,
                    },
                    None,
                )
            };
            let (a, b) = (on_plane(&curves[0])?, on_plane(&curves[1])?);
            let grid = |r: &weldvision_api::ProjectResponse| -> Vec<V2> {
                r.points
                    .iter()
                    .map(|p| V2::new(p.grid_mm[0], p.grid_mm[1]))
                    .collect()
            };
            let (ga, gb) = (grid(&a), grid(&b));
            let rows = sections([&ga, &gb], [&px[0], &px[1]], opts.step_mm, opts.length_mm)
                .ok_or_else(none)?;
            let nozzle = [&a, &b].map(|r| r.points.iter().map(|p| p.nozzle_mm).collect());
            (rows, Some(nozzle))
        }
    };
    let metric = model.pose.is_some();
    let mut along_px = 0.0;
    let mut prev_mid: Option<V2> = None;
    let mut sections = Vec::with_capacity(rows.len());
    let mut widths_px = Vec::with_capacity(rows.len());
    let mut widths_mm = Vec::with_capacity(rows.len());
    for (along, width, _, [pa, pb]) in &rows {
        let mid = (pa + pb) / 2.0;
        if let Some(p) = prev_mid {
            along_px += (mid - p).norm();
        }
        prev_mid = Some(mid);
        let w_px = (pb - pa).norm();
        widths_px.push(w_px);
        if metric {
            widths_mm.push(*width);
        }
        sections.push(WidthSection {
            along_mm: metric.then_some(*along),
            along_px,
            mm: metric.then_some(*width),
            px: w_px,
            edges_px: [[pa.x, pa.y], [pb.x, pb.y]],
        });
    }
    let spx = stats(&widths_px).ok_or_else(none)?;
    let landmarks_nozzle_mm = if metric {
        let m = sections.len() / 2;
        let on = tool_pose::project_through(
            model,
            &ProjectRequest {
                pixels: sections[m].edges_px.to_vec(),
                plane: None,
                robot: None,
            },
            None,
        )?;
        match on.points.as_slice() {
            [a, b] => Some([a.nozzle_mm, b.nozzle_mm]),
            _ => None,
        }
    } else {
        None
    };
    Ok(Profile {
        sections,
        mean_px: spx.mean,
        min_px: spx.min,
        max_px: spx.max,
        ripple_px: spx.ripple,
        mm: stats(&widths_mm),
        landmarks_nozzle_mm,
        points_nozzle_mm: nozzle,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sections_follow_the_axis_and_measure_local_widths() {
        // A bead along +x whose upper edge ripples: width 20 + 2·sin(x/10).
        let xs: Vec<f64> = (0..100).map(|i| i as f64 * 3.0).collect();
        let a: Vec<V2> = xs.iter().map(|&x| V2::new(x, 0.0)).collect();
        let b: Vec<V2> = xs
            .iter()
            .map(|&x| V2::new(x, 20.0 + 2.0 * (x / 10.0).sin()))
            .collect();
        let rows = sections([&a, &b], [&a, &b], 5.0, None).unwrap();
        assert_eq!(rows.len(), 60);
        for (along, w, _, _) in &rows {
            let truth = 20.0 + 2.0 * (along / 10.0).sin();
            // Linear interpolation between points 3 apart on a curve of curvature 0.02.
            assert!((w - truth).abs() < 0.03, "at {along}: {w} vs {truth}");
        }
        // From the other end when the polylines are given from there; a length cut.
        let (ra, rb): (Vec<V2>, Vec<V2>) = (
            a.iter().rev().cloned().collect(),
            b.iter().rev().cloned().collect(),
        );
        let rows = sections([&ra, &rb], [&ra, &rb], 5.0, Some(50.0)).unwrap();
        assert_eq!(rows.len(), 11);
        let truth = 20.0 + 2.0 * (297.0f64 / 10.0).sin();
        assert!((rows[0].1 - truth).abs() < 0.03, "{} vs {truth}", rows[0].1);
        let s = stats(&[1.0, 2.0, 3.0]).unwrap();
        assert!((s.mean - 2.0).abs() < 1e-12 && s.min == 1.0 && s.max == 3.0);
        assert!((s.ripple - (2.0f64 / 3.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn what_the_run_leaves_unseen_counts_slow_change_not_short_ripple() {
        // 6 mm wide, sections every 0.5 mm over 40 mm.
        let along: Vec<f64> = (0..80).map(|i| i as f64 * 0.5).collect();
        let ripple: Vec<f64> = along.iter().map(|x| 6.0 + 0.1 * (x * 6.0).sin()).collect();
        let trend: Vec<f64> = along.iter().map(|x| 6.0 + 0.01 * x).collect();
        let (r, t) = (unseen_u(&ripple, 0.5, 0.5), unseen_u(&trend, 0.5, 0.5));
        // Block means of 2 mm: the trend's scatter 0.115 mm over √20 blocks, times √0.5.
        assert!(r < 0.005, "ripple of 1 mm period: {r}");
        assert!((t - 0.0187).abs() < 0.001, "a 0.4 mm trend: {t}");
        // All of the bead seen: nothing unseen.
        assert_eq!(unseen_u(&trend, 0.5, 1.0), 0.0);
        // Too few sections to show the variation: the prior share of the width stands for it,
        // or their own scatter where that is larger.
        let few = unseen_u(&trend[..3], 0.5, 0.0);
        assert!((few - ALONG_SD_SHARE * 6.005).abs() < 1e-9, "{few}");
        let scattered = unseen_u(&[5.5, 6.5], 0.5, 0.75);
        assert!((scattered - 0.5 * 0.5).abs() < 1e-9, "{scattered}");
        assert_eq!(unseen_u(&[], 0.5, 0.0), 0.0);
    }
}
