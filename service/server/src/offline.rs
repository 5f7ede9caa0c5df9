//! Offline measuring for scripts: frames from a folder or a video file (OpenCV videoio) through a
//! model, one CSV row a frame. Owns reading the frames; the measuring is measure.rs's.

use std::path::{Path, PathBuf};
use std::time::Instant;

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{VideoCapture, CAP_ANY};
use weldvision_api::{MeasureRequest, Model};

use weldvision_measure::measurer::Measurer;
use weldvision_vision::decode::{decode_grey_any_depth, DecodeLimits};

/// Where the frames come from.
pub enum Frames {
    Files(Vec<PathBuf>),
    Video(VideoCapture),
}

impl Frames {
    /// A folder of images (sorted by name) or a video file.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        if path.is_dir() {
            return Ok(Self::Files(image_files(path)?));
        }
        let cap = VideoCapture::from_file(path, CAP_ANY)?;
        if !cap.is_opened()? {
            anyhow::bail!(
                "{} is neither a folder of images nor a video OpenCV can open",
                path.display()
            );
        }
        Ok(Self::Video(cap))
    }

    /// The next frame as grey, with a label for the CSV; `None` at the end.
    fn next(
        &mut self,
        index: usize,
        limits: &DecodeLimits,
    ) -> Option<(String, anyhow::Result<Mat>)> {
        match self {
            Self::Files(files) => {
                let path = files.get(index)?;
                let name = path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let frame = std::fs::read(path)
                    .map_err(anyhow::Error::from)
                    .and_then(|b| {
                        decode_grey_any_depth(&name, &b, limits).map_err(anyhow::Error::from)
                    });
                Some((name, frame))
            }
            Self::Video(cap) => {
                let mut bgr = Mat::default();
                match cap.read(&mut bgr) {
                    Ok(true) if !bgr.empty() => {}
                    _ => return None,
                }
                let mut grey = Mat::default();
                let r = opencv::imgproc::cvt_color_def(
                    &bgr,
                    &mut grey,
                    opencv::imgproc::COLOR_BGR2GRAY,
                )
                .map(|_| grey)
                .map_err(anyhow::Error::from);
                Some((index.to_string(), r))
            }
        }
    }
}

/// The image files (PNG, JPEG, BMP, TIFF by their ending) directly in a folder, in the natural
/// order of their names (`2.png` before `10.png`).
pub fn image_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                ["png", "jpg", "jpeg", "bmp", "tif", "tiff"]
                    .contains(&e.to_ascii_lowercase().as_str())
            })
        })
        .collect();
    weldvision_measure::natural_order::sort_paths(&mut files);
    Ok(files)
}

/// The CSV header of [`measure_to_csv`].
pub const CSV_HEADER: &str = "frame,width_mm,u_mm,min_mm,max_mm,ripple_mm,filtered_mm,\
width_px,min_px,max_px,ripple_px,filtered_px,sections,confidence,note";

/// Measures every frame, writing one row per frame under [`CSV_HEADER`]: the mean width over
/// the measuring length and its spread (mm with a pose, px always), the filtered values, how
/// many sections were measured and the confidence; empty fields where a frame gave no width,
/// with the first warning's code in the last column.
pub fn measure_to_csv(
    model: Model,
    request: MeasureRequest,
    mut frames: Frames,
    out: &mut impl std::io::Write,
) -> anyhow::Result<usize> {
    let mut measurer = Measurer::new(model, request)?;
    let limits = DecodeLimits::default();
    writeln!(out, "{CSV_HEADER}")?;
    let mut n = 0;
    while let Some((label, frame)) = frames.next(n, &limits) {
        n += 1;
        let row = frame.and_then(|grey| {
            let (m, _) = measurer.measure(n as u64 - 1, &grey, None, Instant::now())?;
            Ok(m)
        });
        match row {
            Ok(m) => {
                let w = m.width.flatten();
                let note = m
                    .warnings
                    .first()
                    .map(|w| w.code.clone())
                    .unwrap_or_default();
                let f = |v: Option<f64>, digits: usize| {
                    v.map_or(String::new(), |v| format!("{v:.digits$}"))
                };
                let fields: Vec<String> = match &w {
                    Some(w) => vec![
                        f(w.mm, 4),
                        f(w.u_mm, 4),
                        f(w.min_mm, 4),
                        f(w.max_mm, 4),
                        f(w.ripple_mm, 4),
                        f(w.filtered_mm, 4),
                        f(Some(w.px), 2),
                        f(Some(w.min_px), 2),
                        f(Some(w.max_px), 2),
                        f(Some(w.ripple_px), 2),
                        f(w.filtered_px, 2),
                        w.profile.len().to_string(),
                        f(Some(w.confidence), 3),
                    ],
                    None => vec![String::new(); 13],
                };
                writeln!(out, "{label},{},{note}", fields.join(","))?;
            }
            Err(e) => writeln!(
                out,
                "{label},{}{}",
                ",".repeat(13),
                e.to_string().replace(',', ";")
            )?,
        }
    }
    Ok(n)
}
