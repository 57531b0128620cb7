//! The wire layout of each image schema: one message's bytes -> a [`Parsed`] payload (the
//! header time, and the compressed bytes or the raw geometry and bytes). Pixels are
//! [`super::pixels`]' job; which reader reads which schema is [`super::ImageSchema`]'s.
//!
//! The message definitions are `sensor_msgs/msg/{Image,CompressedImage}.msg`,
//! `std_msgs/msg/Header.msg` and `builtin_interfaces/msg/Time.msg` of ros2/common_interfaces, and
//! `sensor_msgs/msg/{Image,CompressedImage}.msg` and `std_msgs/msg/Header.msg` of ros/common_msgs
//! (ROS 1); the Foxglove ones are at <https://docs.foxglove.dev/docs/visualization/message-schemas/>.
//!
//! - Foxglove, protobuf: the `foxglove` crate's prost structs. JSON: the structs semseq's
//!   recording writer writes, [`JsonCompressedImage`] and [`JsonRawImage`] (`data` is base64,
//!   `timestamp` may be absent, `frame_id` and `format` are not read).
//! - ROS 2, CDR (OMG CDR as used by ROS 2's rmw layers): a 4-byte encapsulation header
//!   (`00 01 00 00` little endian, `00 00 00 00` big endian), then the fields in order, each at
//!   its natural alignment counted from the end of that header; a string is a `uint32` length
//!   that counts a trailing NUL, then the bytes; a `sequence<uint8>` is a `uint32` count, then
//!   the bytes. `Image`: `header {stamp {int32 sec, uint32 nanosec}, string frame_id}, uint32
//!   height, uint32 width, string encoding, uint8 is_bigendian, uint32 step, sequence<uint8>
//!   data`. `CompressedImage`: `header, string format, sequence<uint8> data`.
//! - ROS 1 (wiki.ros.org/msg, "Message serialization"): packed little endian, no alignment, no
//!   encapsulation header; strings and `uint8[]` are a `uint32` length, then the bytes (no NUL).
//!   `Header`: `uint32 seq, time stamp {uint32 sec, uint32 nsec}, string frame_id`; `Image` and
//!   `CompressedImage` then have the same fields as in ROS 2.
//!
//! Header stamps become [`Parsed::header_time`] in ns (a ROS 2 stamp with negative seconds, or a
//! Foxglove JSON stamp past u64 nanoseconds, gives `None`).
//!
//! The `cdr` crate (0.2.4) allocates the length a string or sequence claims before it checks
//! that the bytes are there, so a corrupted length could allocate up to 4 GiB per frame. A cheap
//! walk over the message's fields (`check_cdr_layout`) therefore verifies the encapsulation
//! header and that every length fits in the message before `cdr` decodes it.

use std::borrow::Cow;

use base64::Engine;
use foxglove::Decode;
use serde::Deserialize;

use crate::format::{JsonCompressedImage, JsonRawImage};

/// One message read from the wire: its header stamp and the pixels it carries, not yet decoded.
pub struct Parsed<'a> {
    /// The header stamp in ns (`None`: the message has none, or it is out of range).
    pub header_time: Option<u64>,
    /// The pixels, compressed or raw.
    pub payload: Payload<'a>,
}

/// The pixels a message carries, before decoding.
pub enum Payload<'a> {
    /// JPEG, PNG or WebP bytes.
    Compressed(Cow<'a, [u8]>),
    /// A raw pixel buffer and its geometry.
    Raw(RawPayload<'a>),
}

/// A raw pixel buffer as the message declares it (checked by [`super::pixels`], not here).
pub struct RawPayload<'a> {
    /// Declared width in pixels.
    pub width: usize,
    /// Declared height in pixels.
    pub height: usize,
    /// The raw encoding name (`mono8`, `bgr8`, ...; see [`super::pixels`]).
    pub encoding: String,
    /// Byte order of 16- and 32-bit samples (`is_bigendian` of ROS; Foxglove is little endian).
    pub big_endian: bool,
    /// Bytes per row (0: unpadded).
    pub step: usize,
    /// The pixel bytes.
    pub data: Cow<'a, [u8]>,
}

/// Why a message could not be read.
#[derive(Debug)]
pub enum WireError {
    /// The bytes are not a message of the schema (truncated, a bad header, a wrong type): the
    /// reader's words, which the caller prefixes with `not a <schema> message`.
    NotTheSchema(String),
    /// The message is of the schema, but a field cannot be used (JSON `data` not base64).
    Field(String),
}

/// A reader's error as [`WireError::NotTheSchema`].
fn not(e: impl std::fmt::Display) -> WireError {
    WireError::NotTheSchema(e.to_string())
}

/// What every reader returns.
pub type WireResult<'a> = Result<Parsed<'a>, WireError>;

/// A [`Parsed`] compressed frame.
fn compressed<'a>(header_time: Option<u64>, data: Cow<'a, [u8]>) -> Parsed<'a> {
    Parsed { header_time, payload: Payload::Compressed(data) }
}

/// A [`Parsed`] raw frame.
fn raw(header_time: Option<u64>, raw: RawPayload<'_>) -> Parsed<'_> {
    Parsed { header_time, payload: Payload::Raw(raw) }
}

// ---------------------------------------------------------------------------------------------
// Foxglove, protobuf and JSON

/// `foxglove.CompressedImage`, protobuf.
pub fn foxglove_compressed_protobuf(data: &[u8]) -> WireResult<'static> {
    let m = foxglove::messages::CompressedImage::decode(data).map_err(not)?;
    Ok(compressed(m.timestamp.map(|t| t.total_nanos()), Cow::Owned(m.data.to_vec())))
}

/// `foxglove.CompressedImage`, JSON ([`JsonCompressedImage`]).
pub fn foxglove_compressed_json(data: &[u8]) -> WireResult<'static> {
    let m: JsonCompressedImage = serde_json::from_slice(data).map_err(not)?;
    Ok(compressed(m.timestamp.and_then(|t| t.checked_nanos()), Cow::Owned(b64(&m.data)?)))
}

/// `foxglove.RawImage`, protobuf (little endian: the schema has no byte-order field).
pub fn foxglove_raw_protobuf(data: &[u8]) -> WireResult<'static> {
    let m = foxglove::messages::RawImage::decode(data).map_err(not)?;
    let r = RawPayload {
        width: m.width as usize,
        height: m.height as usize,
        encoding: m.encoding,
        big_endian: false,
        step: m.step as usize,
        data: Cow::Owned(m.data.to_vec()),
    };
    Ok(raw(m.timestamp.map(|t| t.total_nanos()), r))
}

/// `foxglove.RawImage`, JSON ([`JsonRawImage`]; little endian).
pub fn foxglove_raw_json(data: &[u8]) -> WireResult<'static> {
    let m: JsonRawImage = serde_json::from_slice(data).map_err(not)?;
    let r = RawPayload {
        width: m.width,
        height: m.height,
        encoding: m.encoding.into_owned(),
        big_endian: false,
        step: m.step,
        data: Cow::Owned(b64(&m.data)?),
    };
    Ok(raw(m.timestamp.and_then(|t| t.checked_nanos()), r))
}

/// The base64 `data` of a Foxglove JSON message.
fn b64(s: &str) -> Result<Vec<u8>, WireError> {
    base64::engine::general_purpose::STANDARD
        .decode(s)
        .map_err(|e| WireError::Field(format!("data is not base64: {e}")))
}

// ---------------------------------------------------------------------------------------------
// ROS 2 (CDR)

/// ROS 2 `sensor_msgs/msg/Image`, CDR (its layout checked first, see the module documentation).
pub fn ros2_image(data: &[u8]) -> WireResult<'static> {
    check_cdr_layout(data, ROS2_IMAGE_FIELDS).map_err(not)?;
    let m: Ros2Image = cdr::deserialize(data).map_err(not)?;
    let r = RawPayload {
        width: m.width as usize,
        height: m.height as usize,
        encoding: m.encoding,
        big_endian: m.is_bigendian != 0,
        step: m.step as usize,
        data: Cow::Owned(m.data.0),
    };
    Ok(raw(m.header.stamp.nanos(), r))
}

/// ROS 2 `sensor_msgs/msg/CompressedImage`, CDR (its layout checked first).
pub fn ros2_compressed_image(data: &[u8]) -> WireResult<'static> {
    check_cdr_layout(data, ROS2_COMPRESSED_FIELDS).map_err(not)?;
    let m: Ros2CompressedImage = cdr::deserialize(data).map_err(not)?;
    Ok(compressed(m.header.stamp.nanos(), Cow::Owned(m.data.0)))
}

/// `builtin_interfaces/msg/Time`.
#[derive(Deserialize)]
struct Ros2Time {
    sec: i32,
    nanosec: u32,
}

impl Ros2Time {
    fn nanos(&self) -> Option<u64> {
        let sec = u64::try_from(self.sec).ok()?;
        Some(sec * 1_000_000_000 + u64::from(self.nanosec))
    }
}

/// `std_msgs/msg/Header`.
#[derive(Deserialize)]
struct Ros2Header {
    stamp: Ros2Time,
    #[allow(dead_code)] // read to move past it
    frame_id: String,
}

/// `sensor_msgs/msg/Image`.
#[derive(Deserialize)]
struct Ros2Image {
    header: Ros2Header,
    height: u32,
    width: u32,
    encoding: String,
    is_bigendian: u8,
    step: u32,
    data: CdrBytes,
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Deserialize)]
struct Ros2CompressedImage {
    header: Ros2Header,
    #[allow(dead_code)] // the codec is read from the data
    format: String,
    data: CdrBytes,
}

/// A `sequence<uint8>` read in one piece (serde's `Vec<u8>` would be visited byte by byte).
struct CdrBytes(Vec<u8>);

impl<'de> Deserialize<'de> for CdrBytes {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte sequence")
            }
            fn visit_byte_buf<E>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
                Ok(v)
            }
            fn visit_bytes<E>(self, v: &[u8]) -> Result<Vec<u8>, E> {
                Ok(v.to_vec())
            }
        }
        d.deserialize_byte_buf(Visitor).map(CdrBytes)
    }
}

/// The CDR primitive kinds a message is made of, for [`check_cdr_layout`].
#[derive(Clone, Copy)]
enum CdrField {
    U8,
    /// Any 4-byte primitive.
    U32,
    /// A string or a `sequence<uint8>`: a `uint32` length, then that many bytes.
    Bytes,
}

const ROS2_IMAGE_FIELDS: &[(&str, CdrField)] = {
    use CdrField::*;
    &[
        ("header.stamp.sec", U32),
        ("header.stamp.nanosec", U32),
        ("header.frame_id", Bytes),
        ("height", U32),
        ("width", U32),
        ("encoding", Bytes),
        ("is_bigendian", U8),
        ("step", U32),
        ("data", Bytes),
    ]
};

const ROS2_COMPRESSED_FIELDS: &[(&str, CdrField)] = {
    use CdrField::*;
    &[
        ("header.stamp.sec", U32),
        ("header.stamp.nanosec", U32),
        ("header.frame_id", Bytes),
        ("format", Bytes),
        ("data", Bytes),
    ]
};

/// Check the encapsulation header and that every field of `fields` lies inside `data`.
fn check_cdr_layout(data: &[u8], fields: &[(&str, CdrField)]) -> Result<(), String> {
    let little = match data {
        [0, 1, _, _, ..] => true,
        [0, 0, _, _, ..] => false,
        [a, b, _, _, ..] => {
            return Err(format!(
                "CDR encapsulation header {a:02x} {b:02x} is not plain CDR (00 01 little endian, 00 00 big endian)"
            ))
        }
        _ => return Err(format!("{} bytes, shorter than the 4-byte CDR encapsulation header", data.len())),
    };
    let body = &data[4..];
    let mut pos = 0usize;
    for &(name, field) in fields {
        let short = || format!("truncated: {name} does not fit in the {} bytes of the message", data.len());
        match field {
            CdrField::U8 => pos += 1,
            CdrField::U32 => pos = pos.next_multiple_of(4) + 4,
            CdrField::Bytes => {
                pos = pos.next_multiple_of(4);
                let b = body.get(pos..pos + 4).ok_or_else(short)?;
                let b = [b[0], b[1], b[2], b[3]];
                let len = if little { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) };
                pos = (pos + 4).saturating_add(len as usize);
            }
        }
        if pos > body.len() {
            return Err(short());
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// ROS 1

/// ROS 1 `sensor_msgs/Image`, read by hand (borrowing its pixels from the message).
pub fn ros1_image(data: &[u8]) -> WireResult<'_> {
    let mut r = Ros1Reader { data, pos: 0 };
    let header_time = r.header().map_err(not)?;
    Ok(raw(header_time, r.image_fields().map_err(not)?))
}

/// ROS 1 `sensor_msgs/CompressedImage`; `format` is skipped (the codec is read from the data).
pub fn ros1_compressed_image(data: &[u8]) -> WireResult<'_> {
    let mut r = Ros1Reader { data, pos: 0 };
    let header_time = r.header().map_err(not)?;
    r.string("format").map_err(not)?;
    Ok(compressed(header_time, Cow::Borrowed(r.bytes("data").map_err(not)?)))
}

/// A cursor over a ROS 1 message: packed little endian.
struct Ros1Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Ros1Reader<'a> {
    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).filter(|&end| end <= self.data.len()).ok_or_else(|| {
            format!(
                "truncated: {field} needs {n} bytes at offset {}, the message has {} bytes",
                self.pos,
                self.data.len()
            )
        })?;
        let bytes = &self.data[self.pos..end];
        self.pos = end;
        Ok(bytes)
    }

    fn u8(&mut self, field: &str) -> Result<u8, String> {
        Ok(self.take(1, field)?[0])
    }

    fn u32(&mut self, field: &str) -> Result<u32, String> {
        let b = self.take(4, field)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A `uint8[]` (or a string's bytes): `uint32` length, then the bytes.
    fn bytes(&mut self, field: &str) -> Result<&'a [u8], String> {
        let n = self.u32(field)?;
        self.take(n as usize, field)
    }

    fn string(&mut self, field: &str) -> Result<&'a str, String> {
        std::str::from_utf8(self.bytes(field)?).map_err(|e| format!("{field} is not UTF-8: {e}"))
    }

    /// `std_msgs/Header`; returns the stamp in ns.
    fn header(&mut self) -> Result<Option<u64>, String> {
        self.u32("header.seq")?;
        let sec = self.u32("header.stamp.sec")?;
        let nsec = self.u32("header.stamp.nsec")?;
        self.bytes("header.frame_id")?;
        Ok(Some(u64::from(sec) * 1_000_000_000 + u64::from(nsec)))
    }

    /// The fields of `sensor_msgs/Image` after its header, in wire order.
    fn image_fields(&mut self) -> Result<RawPayload<'a>, String> {
        let height = self.u32("height")?;
        let width = self.u32("width")?;
        let encoding = self.string("encoding")?.to_string();
        let big_endian = self.u8("is_bigendian")? != 0;
        let step = self.u32("step")?;
        let data = Cow::Borrowed(self.bytes("data")?);
        Ok(RawPayload {
            width: width as usize,
            height: height as usize,
            encoding,
            big_endian,
            step: step as usize,
            data,
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::input::image::{decode, ImageSchema};

    /// A ROS 2 `Image` by hand: 2x1 mono8, little endian.
    fn ros2_image() -> Vec<u8> {
        let mut m = vec![0u8, 1, 0, 0];
        m.extend(7i32.to_le_bytes());
        m.extend(5u32.to_le_bytes());
        m.extend(4u32.to_le_bytes());
        m.extend(b"cam\0");
        m.extend(1u32.to_le_bytes()); // height
        m.extend(2u32.to_le_bytes()); // width
        m.extend(6u32.to_le_bytes());
        m.extend(b"mono8\0"); // ends at body offset 34
        m.push(0); // is_bigendian: a uint8 needs no alignment
        m.push(0); // padding: step is aligned to 4 (offset 36)
        m.extend(2u32.to_le_bytes()); // step
        m.extend(2u32.to_le_bytes());
        m.extend([11, 22]);
        m
    }

    #[test]
    fn ros2_by_hand_and_every_truncation_is_an_error() {
        let m = ros2_image();
        let d = decode(ImageSchema::Ros2Image, &m).unwrap();
        assert_eq!((d.header_time, d.image.pixels), (Some(7_000_000_005), vec![11, 22]));
        for n in 0..m.len() {
            assert!(decode(ImageSchema::Ros2Image, &m[..n]).is_err(), "prefix {n}");
        }
        let mut bad = m.clone();
        bad[1] = 9;
        assert!(decode(ImageSchema::Ros2Image, &bad).unwrap_err().contains("encapsulation"));
        // a data length far beyond the message is refused before anything is allocated
        let mut huge = m.clone();
        let at = huge.len() - 6;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode(ImageSchema::Ros2Image, &huge).unwrap_err().contains("truncated"));
    }

    #[test]
    fn ros1_every_truncation_is_an_error() {
        let mut m = Vec::new();
        for v in [1u32, 7, 5, 0, 1, 2] {
            m.extend(v.to_le_bytes()); // seq, sec, nsec, frame_id "", height, width
        }
        m.extend(5u32.to_le_bytes());
        m.extend(b"mono8");
        m.push(0);
        m.extend(2u32.to_le_bytes());
        m.extend(2u32.to_le_bytes());
        m.extend([11, 22]);
        let d = decode(ImageSchema::Ros1Image, &m).unwrap();
        assert_eq!((d.header_time, d.image.pixels), (Some(7_000_000_005), vec![11, 22]));
        for n in 0..m.len() {
            assert!(decode(ImageSchema::Ros1Image, &m[..n]).is_err(), "prefix {n}");
        }
    }

    #[test]
    fn json_stamp_overflow_is_no_stamp() {
        let m = br#"{"timestamp":{"sec":18446744073709551615,"nsec":0},"width":1,"height":1,"encoding":"mono8","step":1,"data":"Kg=="}"#;
        let d = decode(ImageSchema::FoxgloveRawJson, m).unwrap();
        assert_eq!((d.header_time, d.image.pixels), (None, vec![42]));
    }

    #[test]
    fn json_needs_neither_stamp_nor_frame_id_nor_format() {
        // Absent, or of another type, or twice: fields semseq does not read stay unread.
        let m = br#"{"frame_id":5,"width":1,"height":1,"encoding":"mono8","step":0,"data":"Kg==","frame_id":null}"#;
        let d = decode(ImageSchema::FoxgloveRawJson, m).unwrap();
        assert_eq!((d.header_time, d.image.pixels), (None, vec![42]));
        let mut png = Vec::new();
        let img = image::GrayImage::from_raw(2, 1, vec![7, 9]).unwrap();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
        let b64 = base64::Engine::encode(&base64::engine::general_purpose::STANDARD, &png);
        let m = format!(r#"{{"timestamp":{{"sec":1,"nsec":2}},"format":7,"data":"{b64}"}}"#);
        let d = decode(ImageSchema::FoxgloveCompressedJson, m.as_bytes()).unwrap();
        assert_eq!((d.header_time, d.image.pixels, d.encoding.as_str()), (Some(1_000_000_002), vec![7, 9], "png"));
        let e = decode(ImageSchema::FoxgloveCompressedJson, br#"{"data":"!"}"#).unwrap_err();
        assert!(e.starts_with("data is not base64"), "{e}");
        let e = decode(ImageSchema::FoxgloveRawJson, br#"{"data":""}"#).unwrap_err();
        assert!(e.starts_with("not a foxglove.RawImage (JSON) message: missing field"), "{e}");
    }
}
