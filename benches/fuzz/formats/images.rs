//! Images (PNG, JPEG, BMP, PNM, TIFF, with headers that lie about their size) and camera files (TOML,
//! OpenCV YAML and JSON).

use std::io::Cursor;
use std::path::Path;

use millpose_core::aruco::dictionary::Dictionary;
use millpose_core::aruco::{Detector, DetectorConfig};
use millpose_core::camera::Camera;
use millpose_core::image::GrayImage;
use millpose_core::limits::{MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE_PX};
use millpose_core::pnp::{PoseConfig, PoseEstimator};
use millpose_core::target::five_face::FiveFaceConfig;
use millpose_sim::scenario::default_camera;
use nalgebra::{Point2, Point3};

use super::{Format, Kind, err, write};
use crate::fuzz::mutate::Rng;

/// A grey image with two markers of the dictionary on a light background.
pub fn marker_image(width: usize, height: usize) -> GrayImage {
    let mut image = GrayImage::new(width, height);
    image.data.fill(210);
    let dictionary = Dictionary::default();
    for (id, x0, y0, cell) in [(3u32, 20usize, 20usize, 12usize), (40, 120, 60, 10)] {
        let bits = dictionary.bits(id).expect("a dictionary id");
        for gy in 0..6 {
            for gx in 0..6 {
                let white = gx > 0 && gy > 0 && gx < 5 && gy < 5 && bits[gy - 1][gx - 1] == 1;
                for y in y0 + gy * cell..y0 + (gy + 1) * cell {
                    for x in x0 + gx * cell..x0 + (gx + 1) * cell {
                        if x < width && y < height {
                            image.data[y * width + x] = if white { 235 } else { 25 };
                        }
                    }
                }
            }
        }
    }
    image
}

pub(super) fn encode(image: &image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    image.write_to(&mut out, format).unwrap_or_else(|e| panic!("{format:?}: {e}"));
    out.into_inner()
}

pub(super) fn image_seeds() -> Vec<Vec<u8>> {
    use image::ImageFormat as F;
    let g = marker_image(240, 180);
    let luma = image::GrayImage::from_raw(240, 180, g.data.clone()).expect("the sizes agree");
    let gray = image::DynamicImage::ImageLuma8(luma);
    let mut out: Vec<Vec<u8>> =
        [F::Png, F::Jpeg, F::Bmp, F::Pnm, F::Tiff].iter().map(|f| encode(&gray, *f)).collect();
    out.push(encode(&image::DynamicImage::ImageRgb8(gray.to_rgb8()), F::Png));
    out.push(encode(&image::DynamicImage::ImageLuma16(gray.to_luma16()), F::Png));
    out.push(encode(&image::DynamicImage::ImageRgba8(gray.to_rgba8()), F::Tiff));
    let tiny = image::DynamicImage::ImageLuma8(image::GrayImage::from_pixel(1, 1, image::Luma([9])));
    out.push(encode(&tiny, F::Png));
    let mut ascii = b"P2\n# a comment\n16 12\n255\n".to_vec();
    for k in 0..16 * 12 {
        ascii.extend_from_slice(format!("{} ", (k * 7) % 256).as_bytes());
    }
    out.push(ascii);
    out
}

/// The CRC-32 of PNG chunks.
pub(super) fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 { (crc >> 1) ^ 0xedb8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

/// Rewrites the size a header claims: PNG's IHDR (with its CRC made right again), BMP's info header,
/// PNM's text header.
pub(super) fn lie_about_size(bytes: &mut Vec<u8>, rng: &mut Rng) {
    let size = *rng.pick(&[0u32, 1, 2, 16383, 16384, 16385, 20000, 60000, 1 << 20, 0x7fff_ffff, 0xffff_ffff]);
    let other = if rng.chance(0.5) { size } else { rng.below(300) as u32 };
    if bytes.starts_with(b"\x89PNG") && bytes.len() >= 33 {
        bytes[16..20].copy_from_slice(&size.to_be_bytes());
        bytes[20..24].copy_from_slice(&other.to_be_bytes());
        if rng.chance(0.3) {
            bytes[24] = *rng.pick(&[1u8, 2, 4, 8, 16, 3, 0]);
            bytes[25] = *rng.pick(&[0u8, 2, 3, 4, 6, 7]);
        }
        let crc = crc32(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
    } else if bytes.starts_with(b"BM") && bytes.len() >= 30 {
        bytes[18..22].copy_from_slice(&size.to_le_bytes());
        let height = if rng.chance(0.3) { (other as i32).wrapping_neg() as u32 } else { other };
        bytes[22..26].copy_from_slice(&height.to_le_bytes());
        if rng.chance(0.3) {
            bytes[28] = *rng.pick(&[0u8, 1, 4, 8, 16, 24, 32, 64]);
        }
    } else if bytes.first() == Some(&b'P') {
        let text = String::from_utf8_lossy(&bytes[..bytes.len().min(40)]).into_owned();
        let mut fields = text.split_ascii_whitespace();
        if let (Some(magic), Some(w), Some(h)) = (fields.next(), fields.next(), fields.next()) {
            let at = text.find(h).map_or(0, |i| i + h.len()).min(bytes.len());
            let _ = w;
            let mut head = format!("{magic}\n{size} {other}").into_bytes();
            head.extend_from_slice(&bytes[at..]);
            *bytes = head;
        }
    }
}

pub(super) fn image(_dir: &Path) -> Format {
    Format {
        name: "image",
        kind: Kind::Binary,
        seeds: image_seeds(),
        check: Box::new(|bytes| {
            let image = GrayImage::decode(bytes)?;
            let (w, h) = (image.width, image.height);
            assert!(w as u64 * h as u64 <= MAX_IMAGE_PIXELS && w.max(h) <= MAX_IMAGE_SIDE_PX as usize);
            assert_eq!(image.data.len(), w * h, "the pixels fill the image");
            if w * h <= 1 << 20 {
                let mut detector = Detector::new(DetectorConfig::default(), w, h);
                let mut found = Vec::new();
                detector.detect(&image.view(), None, &mut found);
                let camera =
                    Camera::pinhole(w as u32, h as u32, 400.0, 400.0, w as f64 / 2.0, h as f64 / 2.0);
                detector.detect(&image.view(), Some(&camera), &mut found);
                let target = FiveFaceConfig::default().build();
                let _ = PoseEstimator::new(PoseConfig::default()).estimate(&camera, &target, &found);
            }
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: Some(lie_about_size),
    }
}

pub(super) fn camera_seeds(dir: &Path) -> Vec<Vec<u8>> {
    let path = dir.join("seed.toml");
    default_camera().save(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut out = vec![std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"))];
    out.push(
        b"width = 640\nheight = 480\nfx = 1100.0\nfy = 1090.0\ncx = 319.5\ncy = 239.5\nskew = 0.5\n\
          distortion = [-0.2, 0.1, 0.001, -0.002, 0.01]\n"
            .to_vec(),
    );
    out.push(
        b"%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   \
          cols: 3\n   dt: d\n   data: [ 1100., 0.5, 319.5, 0., 1090.,\n       239.5, 0., 0., 1. ]\n\
          distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   \
          data: [ -0.2, 0.1, 1.0e-03,\n       -2.0e-03, 1.0e-02 ]\n"
            .to_vec(),
    );
    out.push(
        br#"{ "image_width": 640, "image_height": 480,
  "camera_matrix": { "type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d",
    "data": [1100.0, 0.5, 319.5, 0.0, 1090.0, 239.5, 0.0, 0.0, 1.0] },
  "distortion_coefficients": { "type_id": "opencv-matrix", "rows": 5, "cols": 1, "dt": "d",
    "data": [-0.2, 0.1, 0.001, -0.002, 0.01] } }"#
            .to_vec(),
    );
    out
}

pub(super) fn camera(dir: &Path) -> Format {
    let path = dir.join("camera.toml");
    Format {
        name: "camera",
        kind: Kind::Text,
        seeds: camera_seeds(dir),
        check: Box::new(move |bytes| {
            write(&path, bytes);
            let camera = Camera::load(&path).map_err(err)?;
            let (w, h) = (camera.width, camera.height);
            assert!(u64::from(w) * u64::from(h) <= MAX_IMAGE_PIXELS && w.max(h) <= MAX_IMAGE_SIDE_PX);
            for k in 0..25 {
                let (u, v) = ((k % 5) as f64 / 4.0 * w as f64, (k / 5) as f64 / 4.0 * h as f64);
                if let Some(ray) = camera.unproject(&Point2::new(u, v)) {
                    let _ = camera.project(&Point3::from(ray * 2.0));
                }
                let _ = camera.undistort_pixel(&Point2::new(u, v));
                let _ = camera.project_with_jacobian(&Point3::new(u - w as f64, v, 1000.0));
            }
            if u64::from(w) * u64::from(h) <= 1 << 20 {
                let _ = Detector::new(DetectorConfig::default(), w as usize, h as usize);
            }
            Ok(())
        }),
        generate: None,
        generated_share: 0.0,
        structural: None,
    }
}
