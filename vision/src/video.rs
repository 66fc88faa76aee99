//! `--rec FILE`: the processed video with a telemetry overlay (thesis Fig. 5.8), as an
//! executor [`Observer`]: every published `GrayFrame` becomes one MJPG frame of an AVI
//! (OpenCV videoio), with the corners and ids of the latest `TagDetections` drawn on it
//! and a telemetry line (logical time, number of tags, distance and lateral offset of
//! the first tag from its `MarkerDetections`). A sink: impure (file output), never a
//! block. Several frame channels are written into the same file in publication order.

use dart_framework::exec::Observer;
use dart_framework::msg::{AnySlot, GrayFrame, MarkerDetections, Slot, TagDetections};
use dart_framework::time::Tick;
use opencv::core::{Mat, Point, Scalar, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};

/// The video sink.
pub struct VideoRecorder {
    writer: videoio::VideoWriter,
    size: (u32, u32),
    base_hz: f64,
    tags: Option<TagDetections>,
    markers: Option<MarkerDetections>,
    bgr: Mat,
    /// Frames written.
    pub frames: u64,
    /// First write error, if any (the run goes on).
    pub error: Option<String>,
}

fn cv<T>(r: opencv::Result<T>) -> Result<T, String> {
    r.map_err(|e| e.to_string())
}

impl VideoRecorder {
    /// Opens `path` for `width x height` frames at `fps`; `base_hz` converts ticks to s.
    pub fn create(
        path: &str,
        width: u32,
        height: u32,
        fps: f64,
        base_hz: f64,
    ) -> Result<Self, String> {
        let fourcc = cv(videoio::VideoWriter::fourcc('M', 'J', 'P', 'G'))?;
        let writer = cv(videoio::VideoWriter::new(
            path,
            fourcc,
            fps,
            Size::new(width as i32, height as i32),
            true,
        ))?;
        if !cv(writer.is_opened())? {
            return Err(format!("{path}: cannot open the video writer"));
        }
        Ok(Self {
            writer,
            size: (width, height),
            base_hz,
            tags: None,
            markers: None,
            bgr: Mat::default(),
            frames: 0,
            error: None,
        })
    }

    fn frame(&mut self, tick: Tick, f: &GrayFrame) -> Result<(), String> {
        if (f.width, f.height) != self.size {
            return Err(format!(
                "frame {}x{} does not match the video {}x{}",
                f.width, f.height, self.size.0, self.size.1
            ));
        }
        let n = (f.width * f.height) as usize;
        let px = f.pixels.0.get(..n).ok_or("short frame")?;
        let grey = cv(Mat::new_rows_cols_with_data(
            f.height as i32,
            f.width as i32,
            px,
        ))?;
        cv(imgproc::cvt_color_def(
            &grey,
            &mut self.bgr,
            imgproc::COLOR_GRAY2BGR,
        ))?;
        let green = Scalar::new(0.0, 255.0, 0.0, 0.0);
        let red = Scalar::new(0.0, 0.0, 255.0, 0.0);
        if let Some(t) = &self.tags {
            for tag in t.iter() {
                let p = |i: usize| {
                    let c = tag.corners[i % 4];
                    Point::new(c.x.round() as i32, c.y.round() as i32)
                };
                for i in 0..4 {
                    cv(imgproc::line_def(&mut self.bgr, p(i), p(i + 1), green))?;
                }
                cv(imgproc::circle_def(&mut self.bgr, p(0), 3, red))?;
                cv(imgproc::put_text_def(
                    &mut self.bgr,
                    &tag.id.to_string(),
                    p(0),
                    imgproc::FONT_HERSHEY_SIMPLEX,
                    0.5,
                    red,
                ))?;
            }
        }
        let mut text = format!("t {:.3} s", tick as f64 / self.base_hz);
        if let Some(m) = &self.markers {
            text.push_str(&format!("  tags {}", m.count));
            if let Some(first) = m.iter().next() {
                let p = first.p_marker_cam;
                text.push_str(&format!(
                    "  id {} z {:.3} m x {:+.3} m y {:+.3} m",
                    first.id, p.z, p.x, p.y
                ));
            }
        }
        cv(imgproc::put_text_def(
            &mut self.bgr,
            &text,
            Point::new(8, 20),
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.5,
            green,
        ))?;
        cv(self.writer.write(&self.bgr))?;
        self.frames += 1;
        Ok(())
    }

    /// Closes the file.
    pub fn finish(mut self) -> Result<u64, String> {
        cv(self.writer.release())?;
        match self.error {
            Some(e) => Err(e),
            None => Ok(self.frames),
        }
    }
}

impl Observer for VideoRecorder {
    fn published(&mut self, tick: Tick, _channel: usize, slot: &dyn AnySlot) {
        let any = slot.as_any();
        if let Some(s) = any.downcast_ref::<Slot<TagDetections>>() {
            self.tags = Some(s.value);
        } else if let Some(s) = any.downcast_ref::<Slot<MarkerDetections>>() {
            self.markers = Some(s.value);
        } else if let Some(s) = any.downcast_ref::<Slot<GrayFrame>>()
            && let Err(e) = self.frame(tick, &s.value)
            && self.error.is_none()
        {
            self.error = Some(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::WorldTag;
    use crate::testutil::{look_at, render_tag};
    use dart_blocks::camera_model::CameraModel;
    use nalgebra::Vector3;

    #[test]
    fn writes_a_readable_mjpg_avi() {
        let path = std::env::temp_dir().join(format!("dart-vision-{}.avi", std::process::id()));
        let p = path.to_str().unwrap();
        let mut rec = VideoRecorder::create(p, 660, 660, 30.0, 6600.0).unwrap();
        let tag = WorldTag {
            id: 3,
            size: 0.16,
            p_fixed: (0.0, 0.0, 0.0),
            psi: 0.0,
        };
        let pose = look_at(Vector3::new(0.0, 0.0, 1.0), Vector3::zeros(), 0.0);
        let (frame, ..) = render_tag(CameraModel::default(), tag, &pose, 2.0, 1);
        let slot = Slot {
            value: *frame,
            tick: Some(0),
        };
        for k in 0..5 {
            rec.published(k * 220, 0, &slot);
        }
        assert_eq!(rec.finish().unwrap(), 5);
        let cap = videoio::VideoCapture::from_file(p, videoio::CAP_ANY).unwrap();
        assert!(cap.is_opened().unwrap());
        let n = cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap();
        assert_eq!(n, 5.0);
        std::fs::remove_file(&path).ok();
    }
}
