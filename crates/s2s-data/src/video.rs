//! MP4 video through the system's ffmpeg (installed by scripts/setup.sh): H.264, yuv420p, which
//! lerobot's decoders (torchcodec, PyAV) read.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use crate::{DataError, Image};

/// Keyframe interval; small, like lerobot's own encoder settings, so random access is cheap.
const GOP_FRAMES: u32 = 2;

/// Streams RGB frames into an MP4 file.
pub struct VideoEncoder {
    path: PathBuf,
    child: Option<Child>,
    stdin: Option<ChildStdin>,
    width: u32,
    height: u32,
    frames: u64,
}

impl VideoEncoder {
    pub fn create(path: &Path, width: u32, height: u32, fps: u32) -> Result<VideoEncoder, DataError> {
        if width % 2 != 0 || height % 2 != 0 {
            return Err(DataError::Video { path: path.to_path_buf(), message: format!("yuv420p needs even sizes, got {width}x{height}") });
        }
        let mut child = Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-s", &format!("{width}x{height}"), "-r", &fps.to_string(), "-i", "-"])
            .args(["-c:v", "libx264", "-preset", "veryfast", "-crf", "20", "-pix_fmt", "yuv420p"])
            .args(["-g", &GOP_FRAMES.to_string(), "-movflags", "+faststart", "-f", "mp4"])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|error| DataError::Video {
                path: path.to_path_buf(),
                message: format!("cannot start ffmpeg ({error}); run scripts/setup.sh to install it"),
            })?;
        let stdin = child.stdin.take();
        Ok(VideoEncoder { path: path.to_path_buf(), child: Some(child), stdin, width, height, frames: 0 })
    }

    pub fn push(&mut self, image: &Image) -> Result<(), DataError> {
        if image.width != self.width || image.height != self.height {
            return Err(DataError::Video {
                path: self.path.clone(),
                message: format!("frame is {}x{}, the video {}x{}", image.width, image.height, self.width, self.height),
            });
        }
        let stdin = self.stdin.as_mut().expect("encoder is open");
        stdin.write_all(&image.rgb).map_err(|error| DataError::Video { path: self.path.clone(), message: format!("ffmpeg stopped: {error}") })?;
        self.frames += 1;
        Ok(())
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Closes the stream and waits for ffmpeg to write the file.
    pub fn finish(mut self) -> Result<u64, DataError> {
        drop(self.stdin.take());
        let child = self.child.take().expect("encoder is open");
        let output = child
            .wait_with_output()
            .map_err(|error| DataError::Video { path: self.path.clone(), message: error.to_string() })?;
        if !output.status.success() {
            return Err(DataError::Video { path: self.path.clone(), message: String::from_utf8_lossy(&output.stderr).trim().to_string() });
        }
        Ok(self.frames)
    }
}

/// Number of video frames in an MP4 and its duration (s), by ffprobe.
pub fn probe_frames(path: &Path) -> Result<(u64, f64), DataError> {
    let output = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_packets"])
        .args(["-show_entries", "stream=nb_read_packets,duration", "-of", "csv=p=0"])
        .arg(path)
        .output()
        .map_err(|error| DataError::Video { path: path.to_path_buf(), message: format!("cannot run ffprobe: {error}") })?;
    let text = String::from_utf8_lossy(&output.stdout);
    let fields: Vec<&str> = text.trim().split(',').collect();
    let bad = || DataError::Video { path: path.to_path_buf(), message: format!("not a readable video ({})", String::from_utf8_lossy(&output.stderr).trim()) };
    if !output.status.success() || fields.len() < 2 {
        return Err(bad());
    }
    let duration = fields[0].parse::<f64>().map_err(|_| bad())?;
    let frames = fields[1].parse::<u64>().map_err(|_| bad())?;
    Ok((frames, duration))
}

/// Decodes `frames` RGB frames of `width` x `height` starting at `from_secs`.
pub fn decode_frames(path: &Path, from_secs: f64, frames: u64, width: u32, height: u32) -> Result<Vec<Image>, DataError> {
    let output = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-ss", &format!("{from_secs:.6}"), "-i"])
        .arg(path)
        .args(["-frames:v", &frames.to_string(), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .output()
        .map_err(|error| DataError::Video { path: path.to_path_buf(), message: format!("cannot run ffmpeg: {error}") })?;
    if !output.status.success() {
        return Err(DataError::Video { path: path.to_path_buf(), message: String::from_utf8_lossy(&output.stderr).trim().to_string() });
    }
    let frame_bytes = (width * height * 3) as usize;
    let decoded = output.stdout.len() / frame_bytes;
    if decoded as u64 != frames {
        return Err(DataError::Video { path: path.to_path_buf(), message: format!("expected {frames} frames from {from_secs:.3} s, decoded {decoded}") });
    }
    Ok(output.stdout.chunks_exact(frame_bytes).map(|rgb| Image::new(width, height, rgb.to_vec())).collect())
}
