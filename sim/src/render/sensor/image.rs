//! The frames the sensor delivers.

use millpose_core::image::GrayImage;

use crate::{Error, Result};

/// A frame as the camera delivers it: digital numbers at the configured bit depth.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SensorImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Bit depth of the values.
    pub bit_depth: u32,
    /// Row-major digital numbers.
    pub data: Vec<u16>,
}

impl SensorImage {
    /// The 8-bit image the detector reads (the top 8 bits).
    pub fn to_gray8(&self) -> GrayImage {
        let shift = self.bit_depth.saturating_sub(8);
        GrayImage {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&v| (v >> shift) as u8).collect(),
        }
    }

    /// Encodes a PNG: 8-bit grey at 8 bits, otherwise 16-bit grey with the value in the top bits (as machine
    /// vision cameras pack Mono10/Mono12 into 16 bits), so any viewer shows it at the right brightness.
    pub fn encode_png(&self) -> Result<Vec<u8>> {
        use image::ImageEncoder;
        let mut out = Vec::new();
        let encoder = image::codecs::png::PngEncoder::new_with_quality(
            &mut out,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        );
        let (w, h) = (self.width as u32, self.height as u32);
        let result = if self.bit_depth == 8 {
            let bytes: Vec<u8> = self.data.iter().map(|&v| v as u8).collect();
            encoder.write_image(&bytes, w, h, image::ExtendedColorType::L8)
        } else {
            let shift = 16 - self.bit_depth;
            let bytes: Vec<u8> = self.data.iter().flat_map(|&v| (v << shift).to_be_bytes()).collect();
            encoder.write_image(&bytes, w, h, image::ExtendedColorType::L16)
        };
        result.map_err(|e| Error::config("png", format!("cannot encode: {e}")))?;
        Ok(out)
    }
}
