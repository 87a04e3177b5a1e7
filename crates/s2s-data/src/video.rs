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
        Self::spawn(path, width, height, fps, GOP_FRAMES, 20, &[])
    }

    /// [`create`](Self::create) with a keyframe forced at each frame index of `keyframes` (the
    /// first frame of every episode of a dataset file), so that each episode's frames can later
    /// be copied out of the file without decoding them ([`copy_frames`]).
    pub fn create_with_keyframes(path: &Path, width: u32, height: u32, fps: u32, keyframes: &[u64]) -> Result<VideoEncoder, DataError> {
        Self::spawn(path, width, height, fps, GOP_FRAMES, 20, keyframes)
    }

    /// An encoder for a clip to watch, not to train on (a report's video): one keyframe every
    /// 2 s and a lower quality (CRF 28), so that the file is a fraction of a dataset video's size.
    pub fn create_preview(path: &Path, width: u32, height: u32, fps: u32) -> Result<VideoEncoder, DataError> {
        Self::spawn(path, width, height, fps, fps.saturating_mul(2).max(1), 28, &[])
    }

    fn spawn(path: &Path, width: u32, height: u32, fps: u32, gop: u32, crf: u32, keyframes: &[u64]) -> Result<VideoEncoder, DataError> {
        if !width.is_multiple_of(2) || !height.is_multiple_of(2) {
            return Err(DataError::Video { path: path.to_path_buf(), message: format!("yuv420p needs even sizes, got {width}x{height}") });
        }
        // Create the file ourselves first (never through a link planted at its name), so an
        // unwritable path is reported as what it is.
        crate::fsutil::create_fresh(path)?;
        let mut command = Command::new("ffmpeg");
        command
            .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-s", &format!("{width}x{height}"), "-r", &fps.to_string(), "-i", "-"])
            .args(["-c:v", "libx264", "-preset", "veryfast", "-crf", &crf.to_string(), "-pix_fmt", "yuv420p"])
            .args(["-g", &gop.to_string()]);
        if !keyframes.is_empty() {
            // A quarter frame early, so that rounding never moves a keyframe to the next frame.
            let times: Vec<String> =
                keyframes.iter().map(|&frame| format!("{:.6}", (frame as f64 - 0.25).max(0.0) / f64::from(fps.max(1)))).collect();
            command.args(["-force_key_frames", &times.join(",")]);
        }
        let mut child = command
            .args(["-movflags", "+faststart", "-f", "mp4"])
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
        check_video_file(part)?;
        let absolute = std::path::absolute(part).map_err(DataError::io(part))?;
        let name = absolute.to_str().ok_or_else(|| DataError::Video { path: part.to_path_buf(), message: "the path is not UTF-8".into() })?;
        // The concat list quotes with '...'; a quote inside is closed, escaped and reopened.
        text.push_str(&format!("file '{}'\n", name.replace('\'', "'\\''")));
        text.push_str(&format!("duration {:.6}\n", *frames as f64 / f64::from(fps.max(1))));
    }
    {
        use std::io::Write;
        crate::fsutil::create_fresh(list)?.write_all(text.as_bytes()).map_err(DataError::io(list))?;
    }
    crate::fsutil::clear_for_write(out)?;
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
    let written = Packets::of(out)?;
    if written.list.len() as u64 != frames {
        return Err(DataError::Video {
            path: out.to_path_buf(),
            message: format!("concatenated {frames} frames, the file holds {}", written.list.len()),
        });
    }
    if let Some(off) = written.first_off_time(fps, FRAME_TIME_TOLERANCE_SECS) {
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
    Ok(Packets::of(path)?.times_secs())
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
    Ok(Packets::of(path)?.first_off_time(fps, tolerance))
}

/// Whether `path` holds exactly `frames` frames, each at `index / fps` (what an append that
/// packs into it needs).
pub fn holds_frames_in_place(path: &Path, frames: u64, fps: u32) -> Result<bool, DataError> {
    let packets = Packets::of(path)?;
    Ok(packets.list.len() as u64 == frames && packets.first_off_time(fps, FRAME_TIME_TOLERANCE_SECS).is_none())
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
    let packets = Packets::of(path).map_err(unreadable)?;
    if packets.first_off_time(fps, FRAME_TIME_TOLERANCE_SECS).is_none() {
        return Ok(false);
    }
    let refuse = |message: String| DataError::Video { path: path.to_path_buf(), message };
    let ticks = packets.ticks_per_frame(fps)?;
    let (Some(first), true) = (packets.list.first(), packets.list.windows(2).all(|w| w[0].pts < w[1].pts)) else {
        return Err(refuse("its frames are not stored in display order (B-frames?); re-encode it instead".into()));
    };
    let delay = first.pts - first.dts;
    let file_name = path.file_name().and_then(|n| n.to_str()).unwrap_or("video");
    let tmp = path.with_file_name(format!(".{file_name}.retime"));
    crate::fsutil::clear_for_write(&tmp)?;
    let output = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "mp4", "-i"])
        .arg(path)
        .args(["-map", "0:v:0", "-c", "copy", "-bsf:v", &format!("setts=pts=N*{ticks}:dts=N*{ticks}-{delay}")])
        .args(["-movflags", "+faststart", "-f", "mp4"])
        .arg(&tmp)
        .output()
        .map_err(|error| refuse(format!("cannot run ffmpeg: {error}")))?;
    let checked = if output.status.success() {
        Packets::of(&tmp).and_then(|new| {
            if !new.list.iter().map(|p| p.size).eq(packets.list.iter().map(|p| p.size)) {
                Err(refuse("retiming changed its packets; the file is left as it was".into()))
            } else if let Some(off) = new.first_off_time(fps, FRAME_TIME_TOLERANCE_SECS) {
                Err(refuse(format!("after retiming, {off}; the file is left as it was")))
            } else {
                Ok(())
            }
        })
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
    /// A keyframe: decoding may start here.
    key: bool,
}

/// A video's first stream as ffprobe lists it (one run, nothing decoded): its time base and its
/// packets in decode order.
struct Packets {
    path: PathBuf,
    time_base: (i64, i64),
    list: Vec<Packet>,
}

impl Packets {
    fn of(path: &Path) -> Result<Packets, DataError> {
        let text = ffprobe(path, &["-show_entries", "stream=time_base:packet=pts,dts,size,flags", "-of", "compact=p=1"])?;
        let bad = |line: &str| DataError::Video { path: path.to_path_buf(), message: format!("ffprobe listed '{line}'") };
        let mut packets = Packets { path: path.to_path_buf(), time_base: (0, 0), list: Vec::new() };
        for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
            let mut fields = line.split('|');
            let section = fields.next().unwrap_or_default();
            let values: std::collections::BTreeMap<&str, &str> = fields.filter_map(|field| field.split_once('=')).collect();
            match section {
                "stream" => {
                    let base = values.get("time_base").and_then(|b| b.split_once('/'));
                    let parsed = base.and_then(|(num, den)| Some((num.parse::<i64>().ok()?, den.parse::<i64>().ok()?)));
                    packets.time_base = parsed.filter(|&(num, den)| num > 0 && den > 0).ok_or_else(|| bad(line))?;
                }
                "packet" => {
                    let number = |key: &str| values.get(key).and_then(|v| v.parse::<i64>().ok());
                    let (Some(pts), Some(dts), Some(size), Some(flags)) = (number("pts"), number("dts"), number("size"), values.get("flags")) else {
                        return Err(DataError::Video { path: path.to_path_buf(), message: format!("a packet without timestamps ('{line}')") });
                    };
                    packets.list.push(Packet { pts, dts, size: size.max(0) as u64, key: flags.starts_with('K') });
                }
                _ => return Err(bad(line)),
            }
        }
        if packets.time_base == (0, 0) {
            return Err(DataError::Video { path: path.to_path_buf(), message: "not a readable video (no video stream)".into() });
        }
        Ok(packets)
    }

    /// Every frame's presentation time (s), in display order.
    fn times_secs(&self) -> Vec<f64> {
        let (num, den) = self.time_base;
        let mut times: Vec<f64> = self.list.iter().map(|p| p.pts as f64 * num as f64 / den as f64).collect();
        times.sort_by(f64::total_cmp);
        times
    }

    fn first_off_time(&self, fps: u32, tolerance: f64) -> Option<OffTime> {
        let fps = f64::from(fps.max(1));
        self.times_secs().into_iter().enumerate().find_map(|(index, time)| {
            let expected = index as f64 / fps;
            ((time - expected).abs() > tolerance).then_some(OffTime { frame: index as u64, time_secs: time, expected_secs: expected })
        })
    }

    /// The stream's ticks per frame at `fps`, when its time base holds them exactly.
    fn ticks_per_frame(&self, fps: u32) -> Result<i64, DataError> {
        let (num, den) = self.time_base;
        if fps > 0 && den % (num * i64::from(fps)) == 0 {
            Ok(den / (num * i64::from(fps)))
        } else {
            Err(DataError::Video { path: self.path.clone(), message: format!("its time base {num}/{den} cannot hold 1/{fps} s exactly") })
        }
    }
}

/// The packets of a video's first stream, read once to copy ranges of frames out of it
/// ([`copy_frames`]).
pub struct PacketIndex {
    packets: Packets,
    ticks_per_frame: i64,
}

impl PacketIndex {
    pub fn of(path: &Path, fps: u32) -> Result<PacketIndex, DataError> {
        let packets = Packets::of(path)?;
        Ok(PacketIndex { ticks_per_frame: packets.ticks_per_frame(fps)?, packets })
    }

    /// Whether frames `from .. from + frames` can be copied out without decoding: decoding
    /// starts at a keyframe there, and every frame is stored in display order.
    pub fn can_copy(&self, from: u64, frames: u64) -> bool {
        let list = &self.packets.list;
        let range = from as usize..(from + frames) as usize;
        frames > 0
            && range.end <= list.len()
            && list[range.start].key
            && list[range.clone()].windows(2).all(|w| w[0].pts < w[1].pts && w[0].dts < w[1].dts)
    }
}

/// Copies the frames of each range `(from, frames)` of `index`'s video, in order, into `out`
/// as one video of their own, without decoding them (stream copy: the packets as they are, new
/// timestamps from 0 at `1 / fps`). The ranges must be in increasing order, apart, and each
/// [`PacketIndex::can_copy`]; `out` is checked to hold exactly their packets, each frame at its
/// timestamp.
pub fn copy_frames(index: &PacketIndex, ranges: &[(u64, u64)], fps: u32, out: &Path) -> Result<(), DataError> {
    let source = &index.packets.path;
    let ordered = ranges.windows(2).all(|w| w[0].0 + w[0].1 <= w[1].0);
    if let Some((from, frames)) = ranges.iter().find(|(from, frames)| !index.can_copy(*from, *frames)).or(ranges.first().filter(|_| !ordered)) {
        return Err(DataError::Video {
            path: source.clone(),
            message: format!("frames {from}..{} cannot be copied out (no keyframe where they start, past the end, or out of order)", from + frames),
        });
    }
    let Some((first, _)) = ranges.first() else {
        return Err(DataError::Video { path: out.to_path_buf(), message: "no frames to copy".into() });
    };
    let first = &index.packets.list[*first as usize];
    let (ticks, delay) = (index.ticks_per_frame, first.pts - first.dts);
    // Keep packet n where some range holds it; ',' separates filters, so it is escaped.
    let kept: Vec<String> = ranges.iter().map(|(from, frames)| format!("between(n\\,{from}\\,{})", from + frames - 1)).collect();
    let filters = format!("noise=drop=not({}),setts=pts=N*{ticks}:dts=N*{ticks}-{delay}", kept.join("+"));
    check_video_file(source)?;
    crate::fsutil::clear_for_write(out)?;
    let output = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "mp4", "-i"])
        .arg(source)
        .args(["-map", "0:v:0", "-c", "copy", "-bsf:v", &filters, "-movflags", "+faststart", "-f", "mp4"])
        .arg(out)
        .output()
        .map_err(|error| DataError::Video { path: out.to_path_buf(), message: format!("cannot run ffmpeg: {error}") })?;
    if !output.status.success() {
        return Err(DataError::Video { path: out.to_path_buf(), message: first_line(&output.stderr) });
    }
    let wanted = ranges.iter().flat_map(|(from, frames)| &index.packets.list[*from as usize..(from + frames) as usize]);
    let written = Packets::of(out)?;
    if !written.list.iter().map(|p| p.size).eq(wanted.map(|p| p.size)) {
        return Err(DataError::Video { path: out.to_path_buf(), message: "copying frames out changed their packets".into() });
    }
    if let Some(off) = written.first_off_time(fps, FRAME_TIME_TOLERANCE_SECS) {
        return Err(DataError::Video { path: out.to_path_buf(), message: format!("after copying frames out, {off}") });
    }
    Ok(())
}

/// Checks that a video to read is a plain file ([`crate::fsutil::check_plain_file`]). Every
/// reader also names the format (`-f mp4`): left to probe the content, ffmpeg would follow a
/// playlist saved under an `.mp4` name to files outside the dataset.
fn check_video_file(path: &Path) -> Result<(), DataError> {
    crate::fsutil::check_plain_file(path).map(|_| ())
}

/// ffprobe's output on the first video stream with `args`.
fn ffprobe(path: &Path, args: &[&str]) -> Result<String, DataError> {
    check_video_file(path)?;
    let output = Command::new("ffprobe")
        .args(["-v", "error", "-f", "mp4", "-select_streams", "v:0"])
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

/// Decodes every frame of `path` and discards them: an error names the first damage the decoder
/// met (a probe reads only the container, not the pictures).
pub fn check_decodes(path: &Path) -> Result<(), DataError> {
    check_video_file(path)?;
    let output = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-xerror", "-f", "mp4", "-i"])
        .arg(path)
        .args(["-map", "0:v:0", "-f", "null", "-"])
        .output()
        .map_err(|error| DataError::Video { path: path.to_path_buf(), message: format!("cannot run ffmpeg: {error}") })?;
    if !output.status.success() || !output.stderr.is_empty() {
        return Err(DataError::Corrupt { path: path.to_path_buf(), message: format!("the video cannot be decoded: {}", first_line(&output.stderr)) });
    }
    Ok(())
}

/// Decodes `frames` RGB frames of `width` x `height` starting at `from_secs`.
pub fn decode_frames(path: &Path, from_secs: f64, frames: u64, width: u32, height: u32) -> Result<Vec<Image>, DataError> {
    check_video_file(path)?;
    let output = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-xerror", "-ss", &format!("{from_secs:.6}"), "-f", "mp4", "-i"])
        .arg(path)
        .args(["-frames:v", &frames.to_string(), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .output()
        .map_err(|error| DataError::Video { path: path.to_path_buf(), message: format!("cannot run ffmpeg: {error}") })?;
    // A decoder error (damaged H.264 data) is an error even where ffmpeg goes on and conceals it.
    // The dataset's file is damaged (not this machine's fault): bad input.
    if !output.status.success() || !output.stderr.is_empty() {
        return Err(DataError::Corrupt { path: path.to_path_buf(), message: format!("the video cannot be decoded: {}", first_line(&output.stderr)) });
    }
    let frame_bytes = (width * height * 3) as usize;
    let decoded = output.stdout.len() / frame_bytes;
    if decoded as u64 != frames {
        return Err(DataError::Corrupt {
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
