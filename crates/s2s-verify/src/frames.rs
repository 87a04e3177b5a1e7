//! What a VLM is shown of an episode: a few frames of one camera, evenly spaced from the first
//! to the last, resized and encoded as JPEG (or, for servers that take video, as a short MP4).

use s2s_data::{Episode, Image};

/// Frames sampled from one episode, in time order.
#[derive(Debug, Clone)]
pub struct Sampled {
    pub images: Vec<Image>,
    /// Seconds since the episode's start, one per image.
    pub times_secs: Vec<f32>,
}

/// Indices of `count` frames evenly spaced over `len`, first and last included.
pub fn sample_indices(len: usize, count: usize) -> Vec<usize> {
    match (len, count) {
        (0, _) | (_, 0) => Vec::new(),
        (_, 1) => vec![len - 1],
        _ if count >= len => (0..len).collect(),
        _ => (0..count).map(|i| (i * (len - 1) + (count - 1) / 2) / (count - 1)).collect(),
    }
}

/// Samples `count` frames of `camera` (a name such as `front`, matched against the episode's
/// camera names) resized to `size` x `size`.
pub fn sample(episode: &Episode, camera: &str, count: usize, size: u32) -> Result<Sampled, String> {
    let position = episode
        .cameras
        .iter()
        .position(|name| name == camera || name.rsplit('.').next() == Some(camera))
        .ok_or_else(|| format!("the episode has no camera '{camera}' (it has {})", episode.cameras.join(", ")))?;
    let mut images = Vec::new();
    let mut times_secs = Vec::new();
    for index in sample_indices(episode.len(), count) {
        let frame = &episode.frames[index];
        let image = frame
            .images
            .get(position)
            .ok_or_else(|| format!("frame {index} of the episode has no image of camera '{camera}' (read the episode with its videos)"))?;
        images.push(resize(image, size, size));
        times_secs.push(frame.timestamp_secs);
    }
    if images.is_empty() {
        return Err("the episode has no frames".into());
    }
    Ok(Sampled { images, times_secs })
}

/// Bilinear resize (identity when the size already matches).
pub fn resize(image: &Image, width: u32, height: u32) -> Image {
    if image.width == width && image.height == height {
        return image.clone();
    }
    let (sw, sh) = (image.width as usize, image.height as usize);
    let mut rgb = Vec::with_capacity((width * height * 3) as usize);
    let scale_x = sw as f32 / width as f32;
    let scale_y = sh as f32 / height as f32;
    for y in 0..height as usize {
        let fy = ((y as f32 + 0.5) * scale_y - 0.5).clamp(0.0, (sh - 1) as f32);
        let (y0, wy) = (fy.floor() as usize, fy.fract());
        let y1 = (y0 + 1).min(sh - 1);
        for x in 0..width as usize {
            let fx = ((x as f32 + 0.5) * scale_x - 0.5).clamp(0.0, (sw - 1) as f32);
            let (x0, wx) = (fx.floor() as usize, fx.fract());
            let x1 = (x0 + 1).min(sw - 1);
            for c in 0..3 {
                let at = |xx: usize, yy: usize| f32::from(image.rgb[(yy * sw + xx) * 3 + c]);
                let top = at(x0, y0) * (1.0 - wx) + at(x1, y0) * wx;
                let bottom = at(x0, y1) * (1.0 - wx) + at(x1, y1) * wx;
                rgb.push((top * (1.0 - wy) + bottom * wy).round() as u8);
            }
        }
    }
    Image::new(width, height, rgb)
}

/// Baseline JPEG of `image` at `quality` (1-100).
pub fn encode_jpeg(image: &Image, quality: u8) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let encoder = jpeg_encoder::Encoder::new(&mut out, quality);
    let (width, height) = (u16::try_from(image.width), u16::try_from(image.height));
    let (Ok(width), Ok(height)) = (width, height) else { return Err(format!("image {}x{} is too large for JPEG", image.width, image.height)) };
    encoder.encode(&image.rgb, width, height, jpeg_encoder::ColorType::Rgb).map_err(|error| format!("JPEG encoding failed: {error}"))?;
    Ok(out)
}

/// The sampled frames as an H.264 MP4 (through ffmpeg), played at `fps`.
pub fn encode_mp4(sampled: &Sampled, fps: u32) -> Result<Vec<u8>, String> {
    let first = sampled.images.first().ok_or("no frames to encode")?;
    // A private directory of a random name, made exclusively: nothing planted in $TMPDIR is
    // followed.
    let dir = tempfile::Builder::new().prefix("s2s-vlm-").tempdir().map_err(|e| format!("cannot make a temporary directory: {e}"))?;
    let path = dir.path().join("clip.mp4");
    let mut encoder = s2s_data::video::VideoEncoder::create(&path, first.width, first.height, fps.max(1)).map_err(|e| e.to_string())?;
    for image in &sampled.images {
        encoder.push(image).map_err(|e| e.to_string())?;
    }
    encoder.finish().map_err(|e| e.to_string())?;
    std::fs::read(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_are_even_and_include_both_ends() {
        assert_eq!(sample_indices(10, 4), vec![0, 3, 6, 9]);
        assert_eq!(sample_indices(3, 8), vec![0, 1, 2]);
        assert_eq!(sample_indices(100, 2), vec![0, 99]);
        assert_eq!(sample_indices(5, 1), vec![4]);
        assert!(sample_indices(0, 4).is_empty());
    }

    #[test]
    fn resize_keeps_a_flat_colour_and_halves_a_checkerboard_to_grey() {
        let flat = Image::new(4, 4, [10u8, 200, 30].repeat(16));
        assert_eq!(resize(&flat, 7, 3).rgb, [10u8, 200, 30].repeat(21));
        let checker: Vec<u8> = (0..16).flat_map(|i| if (i % 4 + i / 4) % 2 == 0 { [0u8; 3] } else { [255u8; 3] }).collect();
        let small = resize(&Image::new(4, 4, checker), 2, 2);
        assert!(small.rgb.iter().all(|&v| (100..=155).contains(&v)), "{:?}", small.rgb);
    }

    #[test]
    fn jpeg_starts_and_ends_with_its_markers() {
        let jpeg = encode_jpeg(&Image::new(16, 8, vec![128; 16 * 8 * 3]), 85).unwrap();
        assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
        assert_eq!(&jpeg[jpeg.len() - 2..], &[0xFF, 0xD9]);
    }
}
