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
        Self::spawn(path, width, height, fps, GOP_FRAMES, 20)
    }

    /// An encoder for a clip to watch, not to train on (a report's video): one keyframe every
    /// 2 s and a lower quality (CRF 28), so that the file is a fraction of a dataset video's size.
    pub fn create_preview(path: &Path, width: u32, height: u32, fps: u32) -> Result<VideoEncoder, DataError> {
        Self::spawn(path, width, height, fps, fps.saturating_mul(2).max(1), 28)
    }

    fn spawn(path: &Path, width: u32, height: u32, fps: u32, gop: u32, crf: u32) -> Result<VideoEncoder, DataError> {
        if !width.is_multiple_of(2) || !height.is_multiple_of(2) {
            return Err(DataError::Video { path: path.to_path_buf(), message: format!("yuv420p needs even sizes, got {width}x{height}") });
        }
        // Open the file ourselves first, so an unwritable path is reported as what it is.
        std::fs::File::create(path).map_err(DataError::io(path))?;
        let mut child = Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-s", &format!("{width}x{height}"), "-r", &fps.to_string(), "-i", "-"])
            .args(["-c:v", "libx264", "-preset", "veryfast", "-crf", &crf.to_string(), "-pix_fmt", "yuv420p"])
            .args(["-g", &gop.to_string(), "-movflags", "+faststart", "-f", "mp4"])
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
        let Some(stdin) = self.stdin.as_mut() else {
            return Err(DataError::Video { path: self.path.clone(), message: "the encoder has stopped".into() });
        };
        if let Err(error) = stdin.write_all(&image.rgb) {
            // ffmpeg exited: its own message says why (a full disk, a bad path).
            drop(self.stdin.take());
            let reason = self.child.take().and_then(|child| child.wait_with_output().ok()).map(|output| first_line(&output.stderr));
            let message = match reason {
                Some(reason) if !reason.starts_with("ffmpeg failed") => reason,
                _ => format!("ffmpeg stopped: {error}"),
            };
            return Err(DataError::Video { path: self.path.clone(), message });
        }
        self.frames += 1;
        Ok(())
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Closes the stream and waits for ffmpeg to write the file.
    pub fn finish(mut self) -> Result<u64, DataError> {
        drop(self.stdin.take());
        let Some(child) = self.child.take() else {
            return Err(DataError::Video { path: self.path.clone(), message: "the encoder has stopped".into() });
        };
        let output = child.wait_with_output().map_err(|error| DataError::Video { path: self.path.clone(), message: error.to_string() })?;
        if !output.status.success() {
            return Err(DataError::Video { path: self.path.clone(), message: first_line(&output.stderr) });
        }
        Ok(self.frames)
    }
}

/// Writes the videos `parts` (each with its frame count) one after the other into `out` without
/// re-encoding (ffmpeg's concat demuxer with stream copy, as lerobot packs its own files), through
/// the list file `list`. The parts must come from the same encoder settings ([`VideoEncoder`]'s).
///
/// Each part's duration is written into the list as its frames / `fps`: left to itself the
/// demuxer takes it from the MP4 header, rounded to the millisecond, and every join would move
/// the frames after it off their timestamps by up to 1 ms (lerobot finds a frame by its timestamp,
/// to within 0.1 ms). `out` is checked to hold every frame, each at `index / fps`.
pub fn concat_copy(parts: &[(&Path, u64)], fps: u32, out: &Path, list: &Path) -> Result<(), DataError> {
    let mut text = String::new();
    for (part, frames) in parts {
        let absolute = std::path::absolute(part).map_err(DataError::io(part))?;
        let name = absolute.to_str().ok_or_else(|| DataError::Video { path: part.to_path_buf(), message: "the path is not UTF-8".into() })?;
        // The concat list quotes with '...'; a quote inside is closed, escaped and reopened.
        text.push_str(&format!("file '{}'\n", name.replace('\'', "'\\''")));
        text.push_str(&format!("duration {:.6}\n", *frames as f64 / f64::from(fps.max(1))));
    }
    std::fs::write(list, text).map_err(DataError::io(list))?;
    let output = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "concat", "-safe", "0", "-i"])
        .arg(list)
        .args(["-c", "copy", "-movflags", "+faststart", "-f", "mp4"])
        .arg(out)
        .output()
        .map_err(|error| DataError::Video { path: out.to_path_buf(), message: format!("cannot run ffmpeg: {error}") })?;
    if !output.status.success() {
        return Err(DataError::Video { path: out.to_path_buf(), message: first_line(&output.stderr) });
    }
    let frames: u64 = parts.iter().map(|(_, frames)| frames).sum();
    let written = probe(out)?.frames;
    if written != frames {
        return Err(DataError::Video { path: out.to_path_buf(), message: format!("concatenated {frames} frames, the file holds {written}") });
    }
    if let Some(off) = first_frame_off_time(out, fps, FRAME_TIME_TOLERANCE_SECS)? {
        return Err(DataError::Video { path: out.to_path_buf(), message: format!("after joining, {off}") });
    }
    Ok(())
}

/// How far a frame's presentation time may be from `index / fps`: lerobot's default tolerance
/// when it looks a frame up by its timestamp.
pub const FRAME_TIME_TOLERANCE_SECS: f64 = 1e-4;

/// The presentation time (s) of every frame of a video's first stream, in display order (read
/// from the packets by ffprobe: nothing is decoded).
pub fn frame_times(path: &Path) -> Result<Vec<f64>, DataError> {
    let text = ffprobe(path, &["-show_entries", "packet=pts_time", "-of", "csv=p=0"])?;
    let mut times = Vec::new();
    for line in text.lines().map(|l| l.trim().trim_end_matches(',')).filter(|l| !l.is_empty()) {
        let time: f64 = line
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| DataError::Video { path: path.to_path_buf(), message: format!("a packet without a presentation time ('{line}')") })?;
        times.push(time);
    }
    times.sort_by(f64::total_cmp);
    Ok(times)
}

/// A frame whose presentation time is not where its index puts it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffTime {
    pub frame: u64,
    pub time_secs: f64,
    pub expected_secs: f64,
}

impl std::fmt::Display for OffTime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "frame {} is at {:.6} s, not at {:.6} s (off by {:.2} ms; lerobot looks a frame up by its timestamp, to within {} ms)",
            self.frame,
            self.time_secs,
            self.expected_secs,
            (self.time_secs - self.expected_secs).abs() * 1e3,
            FRAME_TIME_TOLERANCE_SECS * 1e3
        )
    }
}

/// The first frame of `path` more than `tolerance` seconds from `index / fps`, if any.
pub fn first_frame_off_time(path: &Path, fps: u32, tolerance: f64) -> Result<Option<OffTime>, DataError> {
    let fps = f64::from(fps.max(1));
    Ok(frame_times(path)?.into_iter().enumerate().find_map(|(index, time)| {
        let expected = index as f64 / fps;
        ((time - expected).abs() > tolerance).then_some(OffTime { frame: index as u64, time_secs: time, expected_secs: expected })
    }))
}

/// Puts every frame of `path` back at `index / fps` by rewriting its timestamps, for a file whose
/// joins an older build made moved frames off them ([`concat_copy`]'s docs). Stream copy: the
/// packets, so the pictures, stay as they are, which is checked (packet for packet, by size)
/// before the new file replaces the old by an atomic rename. Returns whether it changed the
/// file. A file whose frames are stored out of display order (B-frames), or whose time base
/// cannot hold `1 / fps` exactly, is refused untouched.
pub fn retime(path: &Path, fps: u32) -> Result<bool, DataError> {
    // A video the dataset names that cannot be read is the dataset's fault, not the tool's.
    let unreadable = |error: DataError| match error {
        DataError::Video { path, message } => DataError::Corrupt { path, message },
        other => other,
    };
    if first_frame_off_time(path, fps, FRAME_TIME_TOLERANCE_SECS).map_err(unreadable)?.is_none() {
        return Ok(false);
    }
    let refuse = |message: String| DataError::Video { path: path.to_path_buf(), message };
    let ticks = ticks_per_frame(path, fps)?;
    let packets = packets_of(path)?;
    let (Some(first), true) = (packets.first(), packets.windows(2).all(|w| w[0].pts < w[1].pts)) else {
        return Err(refuse("its frames are not stored in display order (B-frames?); re-encode it instead".into()));
    };
    let delay = first.pts - first.dts;
    let file_name = path.file_name().and_then(|n| n.to_str()).unwrap_or("video");
    let tmp = path.with_file_name(format!(".{file_name}.retime"));
    let output = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y", "-i"])
        .arg(path)
        .args(["-map", "0:v:0", "-c", "copy", "-bsf:v", &format!("setts=pts=N*{ticks}:dts=N*{ticks}-{delay}")])
        .args(["-movflags", "+faststart", "-f", "mp4"])
        .arg(&tmp)
        .output()
        .map_err(|error| refuse(format!("cannot run ffmpeg: {error}")))?;
    let checked = if output.status.success() {
        let same_packets = packets_of(&tmp).map(|new| new.iter().map(|p| p.size).eq(packets.iter().map(|p| p.size)));
        match (same_packets, first_frame_off_time(&tmp, fps, FRAME_TIME_TOLERANCE_SECS)) {
            (Ok(true), Ok(None)) => Ok(()),
            (Ok(false), _) => Err(refuse("retiming changed its packets; the file is left as it was".into())),
            (_, Ok(Some(off))) => Err(refuse(format!("after retiming, {off}; the file is left as it was"))),
            (Err(error), _) | (_, Err(error)) => Err(error),
        }
    } else {
        Err(refuse(first_line(&output.stderr)))
    };
    if let Err(error) = checked {
        let _ = std::fs::remove_file(&tmp);
        return Err(error);
    }
    crate::fsutil::rename_synced(&tmp, path)?;
    Ok(true)
}

/// One packet of a video's first stream, in decode order.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Packet {
    pts: i64,
    dts: i64,
    size: u64,
}

fn packets_of(path: &Path) -> Result<Vec<Packet>, DataError> {
    let text = ffprobe(path, &["-show_entries", "packet=pts,dts,size", "-of", "csv=p=0"])?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|line| {
            let fields: Vec<i64> = line.trim().trim_end_matches(',').split(',').filter_map(|f| f.parse().ok()).collect();
            match fields[..] {
                [pts, dts, size] if size >= 0 => Ok(Packet { pts, dts, size: size as u64 }),
                _ => Err(DataError::Video { path: path.to_path_buf(), message: format!("a packet without timestamps ('{line}')") }),
            }
        })
        .collect()
}

/// The stream's ticks per frame at `fps`, when its time base holds them exactly.
fn ticks_per_frame(path: &Path, fps: u32) -> Result<i64, DataError> {
    let text = ffprobe(path, &["-show_entries", "stream=time_base", "-of", "default=noprint_wrappers=1:nokey=1"])?;
    let base = text.trim();
    let parsed = base.split_once('/').and_then(|(num, den)| Some((num.parse::<i64>().ok()?, den.parse::<i64>().ok()?)));
    match parsed {
        Some((num, den)) if num > 0 && fps > 0 && den % (num * i64::from(fps)) == 0 => Ok(den / (num * i64::from(fps))),
        _ => Err(DataError::Video { path: path.to_path_buf(), message: format!("its time base '{base}' cannot hold 1/{fps} s exactly") }),
    }
}

/// ffprobe's output on the first video stream with `args`.
fn ffprobe(path: &Path, args: &[&str]) -> Result<String, DataError> {
    let output = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0"])
        .args(args)
        .arg(path)
        .output()
        .map_err(|error| DataError::Video { path: path.to_path_buf(), message: format!("cannot run ffprobe: {error}") })?;
    if !output.status.success() {
        return Err(DataError::Video { path: path.to_path_buf(), message: format!("not a readable video ({})", first_line(&output.stderr)) });
    }
    Ok(String::from_utf8_lossy(&output.stdout).into_owned())
}

/// What ffprobe says of a video's first stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoProbe {
    pub frames: u64,
    pub duration_secs: f64,
    pub width: u32,
    pub height: u32,
}

/// Frame count, duration and size of an MP4's first video stream, by ffprobe.
pub fn probe(path: &Path) -> Result<VideoProbe, DataError> {
    let text =
        ffprobe(path, &["-count_packets", "-show_entries", "stream=width,height,nb_read_packets,duration", "-of", "default=noprint_wrappers=1"])?;
    let field = |key: &str| text.lines().find_map(|line| line.strip_prefix(key).and_then(|rest| rest.strip_prefix('=')).map(str::trim));
    let bad = || DataError::Video { path: path.to_path_buf(), message: "not a readable video (no video stream)".into() };
    Ok(VideoProbe {
        frames: field("nb_read_packets").and_then(|v| v.parse().ok()).ok_or_else(bad)?,
        duration_secs: field("duration").and_then(|v| v.parse().ok()).unwrap_or(f64::NAN),
        width: field("width").and_then(|v| v.parse().ok()).ok_or_else(bad)?,
        height: field("height").and_then(|v| v.parse().ok()).ok_or_else(bad)?,
    })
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
        return Err(DataError::Video { path: path.to_path_buf(), message: first_line(&output.stderr) });
    }
    let frame_bytes = (width * height * 3) as usize;
    let decoded = output.stdout.len() / frame_bytes;
    if decoded as u64 != frames {
        return Err(DataError::Video {
            path: path.to_path_buf(),
            message: format!("expected {frames} frames from {from_secs:.3} s, decoded {decoded}"),
        });
    }
    Ok(output.stdout.chunks_exact(frame_bytes).map(|rgb| Image::new(width, height, rgb.to_vec())).collect())
}

/// The first non-empty line of a tool's stderr (the rest is for `--verbose` users to rerun).
fn first_line(stderr: &[u8]) -> String {
    let text = String::from_utf8_lossy(stderr);
    let line = text.lines().map(str::trim).find(|l| !l.is_empty()).unwrap_or("ffmpeg failed without a message");
    line.chars().take(300).collect()
}
