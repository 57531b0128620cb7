//! Decoding one image message into a grey (or colour) image, whatever schema carries it.
//!
//! Each supported schema is one [`ImageSchema`] variant, dispatched by [`decode`]: [`wire`]
//! reads the message's layout into a payload (the header stamp and the compressed bytes or the
//! raw geometry), [`pixels`] turns the payload's bytes into pixels. Errors are plain strings
//! describing the message; the caller adds the file, topic and frame.
//!
//! # Schemas
//!
//! | schema name | schema / message encoding | read with |
//! |---|---|---|
//! | `foxglove.CompressedImage`, `foxglove.RawImage` | `protobuf` / `protobuf` | the `foxglove` crate's prost structs |
//! | the same two | `jsonschema` / `json` | serde (`data` is base64), the structs of [`crate::format`] |
//! | `sensor_msgs/msg/Image`, `sensor_msgs/msg/CompressedImage` (ROS 2) | `ros2msg` or `ros2idl` / `cdr` | the `cdr` crate |
//! | `sensor_msgs/Image`, `sensor_msgs/CompressedImage` (ROS 1) | `ros1msg` / `ros1` | by hand ([`wire`]) |
//!
//! The encoding names are those of the MCAP well-known registry (<https://mcap.dev/spec/registry>).
//! The wire layouts are in [`wire`]; compressed images and the raw encodings in [`pixels`].

pub mod pixels;
pub mod wire;

pub use pixels::{
    decode_compressed, decode_compressed_within, decode_jpeg_scaled, decode_jpeg_scaled_within, decode_raw,
    decode_raw_endian, over_budget, raw_encodings, DEFAULT_MAX_FRAME_PIXELS,
};

use crate::types::GreyImage;
use wire::{Parsed, Payload, RawPayload, WireError};

/// The image schemas semseq reads (the table of the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageSchema {
    /// `foxglove.CompressedImage`, protobuf.
    FoxgloveCompressedProtobuf,
    /// `foxglove.CompressedImage`, JSON.
    FoxgloveCompressedJson,
    /// `foxglove.RawImage`, protobuf.
    FoxgloveRawProtobuf,
    /// `foxglove.RawImage`, JSON.
    FoxgloveRawJson,
    /// ROS 2 `sensor_msgs/msg/Image`, CDR.
    Ros2Image,
    /// ROS 2 `sensor_msgs/msg/CompressedImage`, CDR.
    Ros2CompressedImage,
    /// ROS 1 `sensor_msgs/Image`.
    Ros1Image,
    /// ROS 1 `sensor_msgs/CompressedImage`.
    Ros1CompressedImage,
    /// `foxglove.CompressedVideo`, protobuf: access units decoded in sequence
    /// ([`crate::input::video`]), not one message at a time.
    FoxgloveVideoProtobuf,
    /// `foxglove.CompressedVideo`, JSON.
    FoxgloveVideoJson,
}

impl ImageSchema {
    /// Recognise a channel from its schema name and encodings.
    pub fn detect(schema_name: &str, schema_encoding: &str, message_encoding: &str) -> Option<Self> {
        let json = schema_encoding == "jsonschema" && message_encoding == "json";
        let proto = schema_encoding == "protobuf" && message_encoding == "protobuf";
        let ros2 = matches!(schema_encoding, "ros2msg" | "ros2idl") && message_encoding == "cdr";
        let ros1 = schema_encoding == "ros1msg" && message_encoding == "ros1";
        Some(match schema_name {
            "foxglove.CompressedImage" if proto => Self::FoxgloveCompressedProtobuf,
            "foxglove.CompressedImage" if json => Self::FoxgloveCompressedJson,
            "foxglove.RawImage" if proto => Self::FoxgloveRawProtobuf,
            "foxglove.RawImage" if json => Self::FoxgloveRawJson,
            "sensor_msgs/msg/Image" if ros2 => Self::Ros2Image,
            "sensor_msgs/msg/CompressedImage" if ros2 => Self::Ros2CompressedImage,
            "sensor_msgs/Image" if ros1 => Self::Ros1Image,
            "sensor_msgs/CompressedImage" if ros1 => Self::Ros1CompressedImage,
            "foxglove.CompressedVideo" if proto => Self::FoxgloveVideoProtobuf,
            "foxglove.CompressedVideo" if json => Self::FoxgloveVideoJson,
            _ => return None,
        })
    }

    /// The schema name and encoding, for messages (e.g. `sensor_msgs/msg/Image (ROS 2, CDR)`).
    pub fn describe(self) -> &'static str {
        match self {
            Self::FoxgloveCompressedProtobuf => "foxglove.CompressedImage (protobuf)",
            Self::FoxgloveCompressedJson => "foxglove.CompressedImage (JSON)",
            Self::FoxgloveRawProtobuf => "foxglove.RawImage (protobuf)",
            Self::FoxgloveRawJson => "foxglove.RawImage (JSON)",
            Self::Ros2Image => "sensor_msgs/msg/Image (ROS 2, CDR)",
            Self::Ros2CompressedImage => "sensor_msgs/msg/CompressedImage (ROS 2, CDR)",
            Self::Ros1Image => "sensor_msgs/Image (ROS 1)",
            Self::Ros1CompressedImage => "sensor_msgs/CompressedImage (ROS 1)",
            Self::FoxgloveVideoProtobuf => "foxglove.CompressedVideo (protobuf)",
            Self::FoxgloveVideoJson => "foxglove.CompressedVideo (JSON)",
        }
    }

    /// A video stream: its messages are access units that depend on the ones before.
    pub fn is_video(self) -> bool {
        matches!(self, Self::FoxgloveVideoProtobuf | Self::FoxgloveVideoJson)
    }

    /// A video stream's access unit ([`crate::input::video`]); `None` for image schemas.
    pub fn access_unit(self, data: &[u8]) -> Option<Result<crate::input::video::AccessUnit<'static>, String>> {
        match self {
            Self::FoxgloveVideoProtobuf => Some(crate::input::video::compressed_video_protobuf(data)),
            Self::FoxgloveVideoJson => Some(crate::input::video::compressed_video_json(data)),
            _ => None,
        }
    }
}

/// A decoded frame: the grey image at its recorded size and the header timestamp (ns).
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedImage {
    /// The header stamp of the message in ns (`None` when it has none, see [`wire`]).
    pub header_time: Option<u64>,
    /// The grey frame at its recorded size, before preprocessing.
    pub image: GreyImage,
    /// How the pixels were stored: the raw encoding (`mono8`, `bgr8`, ...) or, for compressed
    /// messages, the codec found in the bytes (`jpeg`, `png`, `webp`).
    pub encoding: String,
}

/// Decode one message of a recognised schema (frames up to [`DEFAULT_MAX_FRAME_PIXELS`]).
pub fn decode(schema: ImageSchema, data: &[u8]) -> Result<DecodedImage, String> {
    decode_with(schema, data, None, DEFAULT_MAX_FRAME_PIXELS)
}

/// [`decode`], with JPEG frames decoded at reduced DCT scale when `jpeg_min_size` is
/// `Some((w, h))`: the smallest of 1/8, 1/4, 1/2 of the coded size that is at least w x h
/// (`ReadOptions::jpeg_scaled_decode`, see [`decode_jpeg_scaled`]). A frame of more than
/// `max_pixels` pixels (`ReadOptions::max_frame_pixels`) is an error, found from its header or
/// raw geometry before its pixels are decoded.
pub fn decode_with(
    schema: ImageSchema,
    data: &[u8],
    jpeg_min_size: Option<(usize, usize)>,
    max_pixels: u64,
) -> Result<DecodedImage, String> {
    let Parsed { header_time, payload } = payload(schema, data)?;
    match payload {
        Payload::Compressed(bytes) => compressed(header_time, &bytes, jpeg_min_size, max_pixels),
        Payload::Raw(r) => {
            raw_within(&r, max_pixels)?;
            Ok(DecodedImage {
                header_time,
                image: decode_raw_endian(r.width, r.height, &r.encoding, r.big_endian, r.step, &r.data)?,
                encoding: r.encoding,
            })
        }
    }
}

/// A decoded colour frame: interleaved 8-bit RGB at the recorded size (what image models take).
#[derive(Debug, Clone, PartialEq)]
pub struct ColourImage {
    /// The header stamp of the message in ns, as in [`DecodedImage::header_time`].
    pub header_time: Option<u64>,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height * 3` bytes, R G B per pixel, row by row.
    pub rgb: Vec<u8>,
}

/// Decode one message of a recognised schema to colour: compressed images through the `image`
/// crate's RGB conversion (alpha dropped, grey replicated), raw `rgb*`/`bgr*` encodings (8- or
/// 16-bit, the high byte) as they are, every other raw encoding as its grey (the rules of
/// [`decode_raw_endian`]) in all three channels ([`pixels::compressed_rgb`],
/// [`pixels::raw_rgb`]). Frames above `max_pixels` are refused as in [`decode_with`].
pub fn decode_colour(schema: ImageSchema, data: &[u8], max_pixels: u64) -> Result<ColourImage, String> {
    let Parsed { header_time, payload } = payload(schema, data)?;
    let (width, height, rgb) = match payload {
        Payload::Compressed(bytes) => pixels::compressed_rgb(&bytes, max_pixels)?,
        Payload::Raw(r) => {
            raw_within(&r, max_pixels)?;
            let rgb = pixels::raw_rgb(r.width, r.height, &r.encoding, r.big_endian, r.step, &r.data)?;
            (r.width, r.height, rgb)
        }
    };
    Ok(ColourImage { header_time, width, height, rgb })
}

/// The header time (ns) of one message, without decoding its pixels (`None` when it has none,
/// or the message cannot be parsed).
pub fn header_time(schema: ImageSchema, data: &[u8]) -> Option<u64> {
    payload(schema, data).ok().and_then(|p| p.header_time)
}

/// `(log time, header stamp)` of each frame, the stamp its log time where the message has none:
/// what the vectors a model computes from the frames are written at (`semseq attributes`,
/// `semseq descriptors`). The header is read without decoding the pixels (cheap next to the
/// network).
pub fn frame_stamps(schema: ImageSchema, frames: &[&crate::input::RawMessage]) -> Vec<(u64, u64)> {
    frames.iter().map(|m| (m.log_time, header_time(schema, &m.data).unwrap_or(m.log_time))).collect()
}

/// Parse one message of a recognised schema with its [`wire`] reader: its header time and its
/// pixels. A message that is not of its schema is `not a <schema> message: <why>`.
fn payload(schema: ImageSchema, data: &[u8]) -> Result<Parsed<'_>, String> {
    let parsed = match schema {
        ImageSchema::FoxgloveCompressedProtobuf => wire::foxglove_compressed_protobuf(data),
        ImageSchema::FoxgloveCompressedJson => wire::foxglove_compressed_json(data),
        ImageSchema::FoxgloveRawProtobuf => wire::foxglove_raw_protobuf(data),
        ImageSchema::FoxgloveRawJson => wire::foxglove_raw_json(data),
        ImageSchema::Ros2Image => wire::ros2_image(data),
        ImageSchema::Ros2CompressedImage => wire::ros2_compressed_image(data),
        ImageSchema::Ros1Image => wire::ros1_image(data),
        ImageSchema::Ros1CompressedImage => wire::ros1_compressed_image(data),
        ImageSchema::FoxgloveVideoProtobuf | ImageSchema::FoxgloveVideoJson => {
            return Err(format!(
                "{} frames are decoded in sequence from the stream's first keyframe (crate::input::video), \
                 not one message at a time",
                schema.describe()
            ))
        }
    };
    parsed.map_err(|e| match e {
        WireError::NotTheSchema(e) => format!("not a {} message: {e}", schema.describe()),
        WireError::Field(e) => e,
    })
}

/// A raw frame's declared size against the pixel budget, before its pixels are touched.
fn raw_within(r: &RawPayload, max_pixels: u64) -> Result<(), String> {
    match over_budget(r.width as u64, r.height as u64, max_pixels) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// A compressed frame: decoded by its magic bytes (at reduced scale when `jpeg_min_size` asks
/// for it and the bytes allow it), the codec named after them.
fn compressed(
    header_time: Option<u64>,
    bytes: &[u8],
    jpeg_min_size: Option<(usize, usize)>,
    max_pixels: u64,
) -> Result<DecodedImage, String> {
    let image = pixels::compressed_grey(bytes, jpeg_min_size, max_pixels)?;
    Ok(DecodedImage { header_time, image, encoding: pixels::codec_name(bytes) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detect_schemas() {
        use ImageSchema::*;
        assert_eq!(ImageSchema::detect("sensor_msgs/msg/Image", "ros2msg", "cdr"), Some(Ros2Image));
        assert_eq!(ImageSchema::detect("sensor_msgs/msg/Image", "ros2idl", "cdr"), Some(Ros2Image));
        assert_eq!(ImageSchema::detect("sensor_msgs/msg/CompressedImage", "ros2msg", "cdr"), Some(Ros2CompressedImage));
        assert_eq!(ImageSchema::detect("sensor_msgs/Image", "ros1msg", "ros1"), Some(Ros1Image));
        assert_eq!(ImageSchema::detect("sensor_msgs/CompressedImage", "ros1msg", "ros1"), Some(Ros1CompressedImage));
        assert_eq!(ImageSchema::detect("sensor_msgs/Image", "ros2msg", "cdr"), None);
        assert_eq!(ImageSchema::detect("sensor_msgs/msg/Image", "ros2msg", "json"), None);
        assert_eq!(ImageSchema::detect("foxglove.RawImage", "protobuf", "protobuf"), Some(FoxgloveRawProtobuf));
    }

    #[test]
    fn compressed_frames_are_scaled_on_request_and_name_their_codec() {
        let img =
            image::RgbImage::from_fn(640, 480, |x, y| image::Rgb([(x / 3) as u8, (y / 2) as u8, ((x + y) / 5) as u8]));
        let mut jpeg = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut jpeg), image::ImageFormat::Jpeg).unwrap();
        let via = compressed(None, &jpeg, Some((64, 32)), DEFAULT_MAX_FRAME_PIXELS).unwrap();
        assert_eq!((via.image.width, via.encoding.as_str()), (80, "jpeg"));
    }

    #[test]
    fn colour_decoding_keeps_colour_order_padding_and_the_high_byte() {
        use foxglove::Encode;
        let raw = |width: u32, height: u32, encoding: &str, step: u32, data: Vec<u8>| {
            let m = foxglove::messages::RawImage {
                width,
                height,
                encoding: encoding.into(),
                step,
                data: data.into(),
                ..Default::default()
            };
            let mut buf = Vec::new();
            m.encode(&mut buf).unwrap();
            decode_colour(ImageSchema::FoxgloveRawProtobuf, &buf, DEFAULT_MAX_FRAME_PIXELS)
        };
        // rgb8, rows padded to 8 bytes: 2x2 pixels.
        let rgb = vec![1, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9, 10, 11, 12, 0, 0];
        let c = raw(2, 2, "rgb8", 8, rgb).unwrap();
        assert_eq!((c.width, c.height), (2, 2));
        assert_eq!(c.rgb, vec![1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]);
        // bgra8: reordered, alpha dropped.
        assert_eq!(raw(1, 1, "bgra8", 0, vec![30, 20, 10, 255]).unwrap().rgb, vec![10, 20, 30]);
        // rgb16 little endian: the high byte of each sample.
        assert_eq!(raw(1, 1, "rgb16", 0, vec![0xff, 1, 0xff, 2, 0xff, 3]).unwrap().rgb, vec![1, 2, 3]);
        // mono8: the grey in all three channels.
        assert_eq!(raw(2, 1, "mono8", 0, vec![9, 200]).unwrap().rgb, vec![9, 9, 9, 200, 200, 200]);
        // Too short a buffer is refused as the grey decoder refuses it.
        let e = raw(2, 2, "rgb8", 0, vec![0; 11]).unwrap_err();
        assert!(e.contains("needs 12 bytes"), "{e}");
    }
}
