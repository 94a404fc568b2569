//! Grey images for ROS maps: PGM (P2 ASCII and P5 binary, any maxval) and PNG
//! (grey or colour; colour channels are averaged and alpha ignored, as
//! map_server does). Values come back as brightness in [0, 1], rows top first.

use super::MapError;
use std::path::Path;

pub struct GreyImage {
    pub width: usize,
    pub height: usize,
    /// Brightness in [0, 1] (0 black, 1 white), row-major, top row first.
    pub pixels: Vec<f32>,
}

pub fn load(path: &Path) -> Result<GreyImage, MapError> {
    let bytes = std::fs::read(path)
        .map_err(|e| MapError::new(path, "file", format!("cannot read image: {e}")))?;
    if bytes.starts_with(b"P5") || bytes.starts_with(b"P2") {
        parse_pgm(path, &bytes)
    } else if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
        parse_png(path, &bytes)
    } else {
        Err(MapError::new(
            path,
            "file",
            "unknown image format: accepted are PGM (P2, P5) and PNG",
        ))
    }
}

/// Parses a PGM (P2 or P5) image.
pub fn parse_pgm(path: &Path, b: &[u8]) -> Result<GreyImage, MapError> {
    let bad = |m: &str| MapError::new(path, "PGM header", m.to_string());
    let mut pos = 2;
    let next_token = |pos: &mut usize| -> Option<String> {
        loop {
            while *pos < b.len() && b[*pos].is_ascii_whitespace() {
                *pos += 1;
            }
            if *pos < b.len() && b[*pos] == b'#' {
                while *pos < b.len() && b[*pos] != b'\n' {
                    *pos += 1;
                }
                continue;
            }
            break;
        }
        let start = *pos;
        while *pos < b.len() && !b[*pos].is_ascii_whitespace() {
            *pos += 1;
        }
        (start < *pos).then(|| String::from_utf8_lossy(&b[start..*pos]).into_owned())
    };
    let num = |pos: &mut usize, what: &str| -> Result<usize, MapError> {
        next_token(pos)
            .and_then(|t| t.parse::<usize>().ok())
            .ok_or_else(|| bad(&format!("expected {what} (a positive integer)")))
    };
    let width = num(&mut pos, "width")?;
    let height = num(&mut pos, "height")?;
    let maxval = num(&mut pos, "maxval")?;
    if width == 0 || height == 0 || !(1..=65535).contains(&maxval) {
        return Err(bad("width and height must be > 0 and maxval in 1..=65535"));
    }
    let n = width
        .checked_mul(height)
        .filter(|n| *n <= 1 << 28)
        .ok_or_else(|| bad("image too large"))?;
    let scale = 1.0 / maxval as f32;
    let mut pixels = Vec::with_capacity(n);
    if b.starts_with(b"P5") {
        pos += 1; // the single whitespace after maxval
        let bpp = if maxval < 256 { 1 } else { 2 };
        let data = b.get(pos..pos + n * bpp).ok_or_else(|| {
            MapError::new(
                path,
                "PGM data",
                format!("expected {} bytes of pixels", n * bpp),
            )
        })?;
        for k in 0..n {
            let v = if bpp == 1 {
                data[k] as usize
            } else {
                (data[2 * k] as usize) << 8 | data[2 * k + 1] as usize
            };
            pixels.push(v.min(maxval) as f32 * scale);
        }
    } else {
        for k in 0..n {
            let v = num(&mut pos, &format!("pixel {k}"))?;
            pixels.push(v.min(maxval) as f32 * scale);
        }
    }
    Ok(GreyImage {
        width,
        height,
        pixels,
    })
}

fn parse_png(path: &Path, bytes: &[u8]) -> Result<GreyImage, MapError> {
    let bad = |e: &dyn std::fmt::Display| MapError::new(path, "PNG", e.to_string());
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| bad(&e))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| bad(&"image too large"))?;
    let mut buf = vec![0u8; size];
    let info = reader.next_frame(&mut buf).map_err(|e| bad(&e))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let ch = info.color_type.samples();
    let colour = match info.color_type {
        png::ColorType::GrayscaleAlpha | png::ColorType::Rgba => ch - 1,
        _ => ch,
    };
    let mut pixels = Vec::with_capacity(w * h);
    for row in buf[..info.buffer_size()].chunks(info.line_size) {
        for px in row.chunks(ch).take(w) {
            let s: u32 = px[..colour].iter().map(|&v| v as u32).sum();
            pixels.push(s as f32 / (255.0 * colour as f32));
        }
    }
    Ok(GreyImage {
        width: w,
        height: h,
        pixels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_p2_and_p5_agree() {
        let p = Path::new("x.pgm");
        let a = parse_pgm(p, b"P2\n# comment\n3 1\n255\n0 128 255\n").unwrap();
        let mut p5 = b"P5 3 1 255\n".to_vec();
        p5.extend_from_slice(&[0, 128, 255]);
        let b = parse_pgm(p, &p5).unwrap();
        assert_eq!((a.width, a.height), (3, 1));
        assert_eq!(a.pixels, b.pixels);
        assert!((a.pixels[1] - 128.0 / 255.0).abs() < 1e-6);
        assert!(parse_pgm(p, b"P5 3 1 255\n\x00").is_err());
        assert!(parse_pgm(p, b"P2 x 1 255\n").is_err());
    }
}
