//! Decoding one image message into a grey image, whatever schema carries it.
//!
//! Each supported schema is one [`ImageSchema`] variant with its decoder; a new message type
//! (ROS 2 `sensor_msgs/msg/Image`, ...) is one more variant and one more arm in [`decode`].
//! Compressed data are decoded by their magic bytes, not by the `format` string.

use base64::Engine;
use foxglove::Decode;
use serde::Deserialize;

use crate::preprocess::rgb_to_grey;
use crate::types::GreyImage;

/// The image schemas semseq reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageSchema {
    FoxgloveCompressedProtobuf,
    FoxgloveCompressedJson,
    FoxgloveRawProtobuf,
    FoxgloveRawJson,
}

impl ImageSchema {
    /// Recognise a channel from its schema name and encodings.
    pub fn detect(schema_name: &str, schema_encoding: &str, message_encoding: &str) -> Option<Self> {
        let json = schema_encoding == "jsonschema" && message_encoding == "json";
        let proto = schema_encoding == "protobuf" && message_encoding == "protobuf";
        match (schema_name, proto, json) {
            ("foxglove.CompressedImage", true, _) => Some(Self::FoxgloveCompressedProtobuf),
            ("foxglove.CompressedImage", _, true) => Some(Self::FoxgloveCompressedJson),
            ("foxglove.RawImage", true, _) => Some(Self::FoxgloveRawProtobuf),
            ("foxglove.RawImage", _, true) => Some(Self::FoxgloveRawJson),
            _ => None,
        }
    }
}

/// A decoded frame: the grey image at its recorded size and the header timestamp (ns).
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedImage {
    pub header_time: Option<u64>,
    pub image: GreyImage,
}

#[derive(Deserialize)]
struct JsonTime {
    sec: u64,
    nsec: u64,
}

impl JsonTime {
    fn nanos(&self) -> u64 {
        self.sec * 1_000_000_000 + self.nsec
    }
}

#[derive(Deserialize)]
struct JsonCompressed {
    timestamp: Option<JsonTime>,
    data: String,
}

#[derive(Deserialize)]
struct JsonRaw {
    timestamp: Option<JsonTime>,
    width: usize,
    height: usize,
    encoding: String,
    step: usize,
    data: String,
}

fn b64(s: &str) -> Result<Vec<u8>, String> {
    base64::engine::general_purpose::STANDARD.decode(s).map_err(|e| format!("data is not base64: {e}"))
}

/// Decode one message of a recognised schema.
pub fn decode(schema: ImageSchema, data: &[u8]) -> Result<DecodedImage, String> {
    match schema {
        ImageSchema::FoxgloveCompressedProtobuf => {
            let m = foxglove::messages::CompressedImage::decode(data)
                .map_err(|e| format!("not a foxglove.CompressedImage protobuf message: {e}"))?;
            Ok(DecodedImage { header_time: m.timestamp.map(|t| t.total_nanos()), image: decode_compressed(&m.data)? })
        }
        ImageSchema::FoxgloveCompressedJson => {
            let m: JsonCompressed = serde_json::from_slice(data)
                .map_err(|e| format!("not a foxglove.CompressedImage JSON message: {e}"))?;
            Ok(DecodedImage { header_time: m.timestamp.map(|t| t.nanos()), image: decode_compressed(&b64(&m.data)?)? })
        }
        ImageSchema::FoxgloveRawProtobuf => {
            let m = foxglove::messages::RawImage::decode(data)
                .map_err(|e| format!("not a foxglove.RawImage protobuf message: {e}"))?;
            Ok(DecodedImage {
                header_time: m.timestamp.map(|t| t.total_nanos()),
                image: decode_raw(m.width as usize, m.height as usize, &m.encoding, m.step as usize, &m.data)?,
            })
        }
        ImageSchema::FoxgloveRawJson => {
            let m: JsonRaw =
                serde_json::from_slice(data).map_err(|e| format!("not a foxglove.RawImage JSON message: {e}"))?;
            Ok(DecodedImage {
                header_time: m.timestamp.map(|t| t.nanos()),
                image: decode_raw(m.width, m.height, &m.encoding, m.step, &b64(&m.data)?)?,
            })
        }
    }
}

/// JPEG, PNG or WebP bytes to grey (MATLAB `rgb2gray` weights for colour images).
pub fn decode_compressed(bytes: &[u8]) -> Result<GreyImage, String> {
    let format =
        image::guess_format(bytes).map_err(|_| "compressed data is not a JPEG, PNG or WebP image".to_string())?;
    let img = image::load_from_memory_with_format(bytes, format)
        .map_err(|e| format!("cannot decode {format:?} data: {e}"))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let pixels = match img {
        image::DynamicImage::ImageLuma8(g) => g.into_raw(),
        other => other.to_rgb8().pixels().map(|p| rgb_to_grey(p[0], p[1], p[2])).collect(),
    };
    Ok(GreyImage::new(w, h, pixels))
}

/// Grey value of one pixel's bytes.
type PixelToGrey = fn(&[u8]) -> u8;

/// Bytes per pixel and the grey conversion of one pixel, per raw encoding.
fn raw_layout(encoding: &str) -> Option<(usize, PixelToGrey)> {
    Some(match encoding {
        "mono8" | "8UC1" => (1, |p| p[0]),
        "rgb8" => (3, |p| rgb_to_grey(p[0], p[1], p[2])),
        // 8UC3 is BGR: the foxglove.RawImage documentation says so, and OpenCV stores it so.
        "bgr8" | "8UC3" => (3, |p| rgb_to_grey(p[2], p[1], p[0])),
        "rgba8" => (4, |p| rgb_to_grey(p[0], p[1], p[2])),
        "bgra8" => (4, |p| rgb_to_grey(p[2], p[1], p[0])),
        // 16-bit little endian (foxglove.RawImage has no endianness flag): the high byte.
        "mono16" | "16UC1" => (2, |p| p[1]),
        _ => return None,
    })
}

/// A raw pixel buffer (rows of `step` bytes, possibly padded) to grey.
pub fn decode_raw(width: usize, height: usize, encoding: &str, step: usize, data: &[u8]) -> Result<GreyImage, String> {
    let (bpp, grey) = raw_layout(encoding).ok_or_else(|| {
        format!("raw encoding {encoding:?} is not supported (supported: mono8, 8UC1, rgb8, bgr8, 8UC3, rgba8, bgra8, mono16, 16UC1)")
    })?;
    if width == 0 || height == 0 {
        return Err(format!("raw image has size {width}x{height}"));
    }
    let row = width * bpp;
    let step = if step == 0 { row } else { step };
    if step < row {
        return Err(format!("step {step} is smaller than width {width} x {bpp} bytes"));
    }
    let need = step * (height - 1) + row;
    if data.len() < need {
        return Err(format!("raw image {width}x{height} {encoding} needs {need} bytes, message has {}", data.len()));
    }
    let mut pixels = Vec::with_capacity(width * height);
    for y in 0..height {
        let r = &data[y * step..y * step + row];
        pixels.extend(r.chunks_exact(bpp).map(grey));
    }
    Ok(GreyImage::new(width, height, pixels))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_encodings_and_padding() {
        let rgb = [255u8, 0, 0, 0, 255, 0];
        assert_eq!(decode_raw(2, 1, "rgb8", 0, &rgb).unwrap().pixels, vec![76, 150]);
        let bgr = [0u8, 0, 255, 0, 255, 0];
        assert_eq!(decode_raw(2, 1, "bgr8", 6, &bgr).unwrap().pixels, vec![76, 150]);
        assert_eq!(decode_raw(2, 1, "8UC3", 6, &bgr).unwrap().pixels, vec![76, 150]);
        // two rows of 2 mono8 pixels, padded to step 4
        let padded = [1u8, 2, 99, 99, 3, 4];
        assert_eq!(decode_raw(2, 2, "mono8", 4, &padded).unwrap().pixels, vec![1, 2, 3, 4]);
        assert!(decode_raw(2, 2, "mono8", 4, &padded[..5]).is_err());
        assert!(decode_raw(2, 1, "yuv422_weird", 0, &rgb).unwrap_err().contains("yuv422_weird"));
    }

    #[test]
    fn compressed_png_round_trip() {
        let img = image::GrayImage::from_raw(3, 2, vec![0, 10, 20, 30, 40, 50]).unwrap();
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        assert_eq!(decode_compressed(&png).unwrap().pixels, vec![0, 10, 20, 30, 40, 50]);
        assert!(decode_compressed(b"not an image").is_err());
    }
}
