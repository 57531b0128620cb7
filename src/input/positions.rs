//! Position channels of a recording (GNSS fixes or poses) and the ground truth they give:
//! `--ground-truth gps:RADIUS` and `pose:RADIUS`. The channel is found by schema (or named by
//! `position_topic`), its messages decoded by the small readers below, and each kept frame's
//! position interpolated at its stamp (its image's header stamp, else its log time, as
//! [`super::image::frame_stamps`] pairs them); the numeric part is [`crate::position`].
//!
//! The wire layouts read (only the fields needed; a message cut off before them is an error):
//!
//! | schema | encoding | fields read |
//! |---|---|---|
//! | `sensor_msgs/msg/NavSatFix` | ROS 2 CDR | `header {stamp {int32 sec, uint32 nanosec}, string frame_id}`, `status {int8 status, uint16 service}`, `float64 latitude, longitude, altitude` |
//! | `sensor_msgs/NavSatFix` | ROS 1 | `header {uint32 seq, time stamp {uint32 sec, nsec}, string frame_id}`, then the same |
//! | `nav_msgs/msg/Odometry` | ROS 2 CDR | `header`, `string child_frame_id`, `pose {pose {position {float64 x, y, z}, ...}, ...}` |
//! | `nav_msgs/Odometry` | ROS 1 | the same with the ROS 1 header |
//! | `geometry_msgs/msg/PoseStamped` | ROS 2 CDR | `header`, `pose {position {float64 x, y, z}, ...}` |
//! | `geometry_msgs/PoseStamped` | ROS 1 | the same with the ROS 1 header |
//! | `foxglove.LocationFix` | protobuf, JSON | `timestamp`, `frame_id`, `latitude`, `longitude`, `altitude` |
//! | `foxglove.PoseInFrame` | protobuf, JSON | `timestamp`, `frame_id`, `pose.position {x, y, z}` |
//!
//! Sources: `sensor_msgs/msg/NavSatFix.msg` and `NavSatStatus.msg`, `nav_msgs/msg/Odometry.msg`,
//! `geometry_msgs/msg/{PoseStamped,PoseWithCovariance,Pose,Point}.msg`, `std_msgs/msg/Header.msg`
//! of ros2/common_interfaces (the ROS 1 definitions in ros/common_msgs have the same fields, and
//! `Header` a leading `uint32 seq`); Foxglove's `LocationFix.proto` and `PoseInFrame.proto`
//! (<https://docs.foxglove.dev/docs/visualization/message-schemas/>), decoded with the
//! `foxglove` crate's prost structs as the image readers do. ROS 2 CDR: a 4-byte encapsulation
//! header (`00 01` little endian, `00 00` big endian, then 2 option bytes), then the fields,
//! each aligned to its size counted from the end of that header; a string is a `uint32` length
//! counting a trailing NUL, then the bytes. ROS 1 (wiki.ros.org/msg, "Message serialization"):
//! packed little endian, no alignment; a string is a `uint32` length, then the bytes.
//!
//! Which fixes are used: a `NavSatFix` with `status.status == -1` (`STATUS_NO_FIX`) is skipped,
//! and so is any fix or pose with a NaN (or infinite) latitude, longitude or coordinate; both are
//! counted in a warning. A fix's time is its header stamp (`timestamp`), else its log time
//! (a ROS 2 stamp with negative seconds has none), as for frames. Poses of both traversals must
//! be in one map frame: a `frame_id` that differs between or within the recordings is refused.

use std::collections::BTreeSet;
use std::path::Path;

use foxglove::Decode;
use serde::Deserialize;

use super::Recording;
use crate::error::{Error, Result};
use crate::position::{self, Fix, Space};
use crate::setting::Setting;

/// What a position ground truth is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PositionKind {
    /// GNSS fixes (`NavSatFix`, `foxglove.LocationFix`): haversine distance.
    Gps,
    /// Poses in a map frame (`Odometry`, `PoseStamped`, `foxglove.PoseInFrame`): Euclidean.
    Pose,
}

impl PositionKind {
    /// `gps` or `pose`, as `--ground-truth` spells it.
    pub fn name(self) -> &'static str {
        match self {
            PositionKind::Gps => "gps",
            PositionKind::Pose => "pose",
        }
    }

    /// The coordinates its positions are in.
    pub fn space(self) -> Space {
        match self {
            PositionKind::Gps => Space::Geodetic,
            PositionKind::Pose => Space::Cartesian,
        }
    }

    /// The schemas it reads, for messages.
    fn schemas(self) -> &'static str {
        match self {
            PositionKind::Gps => {
                "sensor_msgs/msg/NavSatFix (ROS 2), sensor_msgs/NavSatFix (ROS 1) or foxglove.LocationFix"
            }
            PositionKind::Pose => {
                "nav_msgs/Odometry or geometry_msgs/PoseStamped (ROS 2 or ROS 1), or foxglove.PoseInFrame"
            }
        }
    }
}

/// The position schemas semseq reads (the table of the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PositionSchema {
    /// `sensor_msgs/msg/NavSatFix`, ROS 2 CDR.
    Ros2NavSatFix,
    /// `sensor_msgs/NavSatFix`, ROS 1.
    Ros1NavSatFix,
    /// `foxglove.LocationFix`, protobuf.
    LocationFixProtobuf,
    /// `foxglove.LocationFix`, JSON.
    LocationFixJson,
    /// `nav_msgs/msg/Odometry`, ROS 2 CDR.
    Ros2Odometry,
    /// `nav_msgs/Odometry`, ROS 1.
    Ros1Odometry,
    /// `geometry_msgs/msg/PoseStamped`, ROS 2 CDR.
    Ros2PoseStamped,
    /// `geometry_msgs/PoseStamped`, ROS 1.
    Ros1PoseStamped,
    /// `foxglove.PoseInFrame`, protobuf.
    PoseInFrameProtobuf,
    /// `foxglove.PoseInFrame`, JSON.
    PoseInFrameJson,
}

impl PositionSchema {
    /// Recognise a channel from its schema name and encodings (the MCAP well-known registry's
    /// names, as [`super::image::ImageSchema::detect`]).
    pub fn detect(schema_name: &str, schema_encoding: &str, message_encoding: &str) -> Option<Self> {
        let json = message_encoding == "json";
        let proto = schema_encoding == "protobuf" && message_encoding == "protobuf";
        let ros2 = message_encoding == "cdr";
        let ros1 = message_encoding == "ros1";
        Some(match schema_name {
            "sensor_msgs/msg/NavSatFix" if ros2 => Self::Ros2NavSatFix,
            "sensor_msgs/NavSatFix" if ros1 => Self::Ros1NavSatFix,
            "foxglove.LocationFix" if proto => Self::LocationFixProtobuf,
            "foxglove.LocationFix" if json => Self::LocationFixJson,
            "nav_msgs/msg/Odometry" if ros2 => Self::Ros2Odometry,
            "nav_msgs/Odometry" if ros1 => Self::Ros1Odometry,
            "geometry_msgs/msg/PoseStamped" if ros2 => Self::Ros2PoseStamped,
            "geometry_msgs/PoseStamped" if ros1 => Self::Ros1PoseStamped,
            "foxglove.PoseInFrame" if proto => Self::PoseInFrameProtobuf,
            "foxglove.PoseInFrame" if json => Self::PoseInFrameJson,
            _ => return None,
        })
    }

    /// Whether it carries GNSS fixes or poses.
    pub fn kind(self) -> PositionKind {
        match self {
            Self::Ros2NavSatFix | Self::Ros1NavSatFix | Self::LocationFixProtobuf | Self::LocationFixJson => {
                PositionKind::Gps
            }
            _ => PositionKind::Pose,
        }
    }

    /// The schema name and encoding, for messages.
    pub fn describe(self) -> &'static str {
        match self {
            Self::Ros2NavSatFix => "sensor_msgs/msg/NavSatFix (ROS 2, CDR)",
            Self::Ros1NavSatFix => "sensor_msgs/NavSatFix (ROS 1)",
            Self::LocationFixProtobuf => "foxglove.LocationFix (protobuf)",
            Self::LocationFixJson => "foxglove.LocationFix (JSON)",
            Self::Ros2Odometry => "nav_msgs/msg/Odometry (ROS 2, CDR)",
            Self::Ros1Odometry => "nav_msgs/Odometry (ROS 1)",
            Self::Ros2PoseStamped => "geometry_msgs/msg/PoseStamped (ROS 2, CDR)",
            Self::Ros1PoseStamped => "geometry_msgs/PoseStamped (ROS 1)",
            Self::PoseInFrameProtobuf => "foxglove.PoseInFrame (protobuf)",
            Self::PoseInFrameJson => "foxglove.PoseInFrame (JSON)",
        }
    }
}

/// One position message as read from the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The header stamp (ns), where the message has one in range.
    pub stamp: Option<u64>,
    /// Latitude, longitude (degrees), altitude (m); or x, y, z (m).
    pub position: [f64; 3],
    /// The header's `frame_id`.
    pub frame_id: String,
    /// `NavSatFix` `status.status == STATUS_NO_FIX` (-1).
    pub no_fix: bool,
}

/// A cursor over one message's bytes: ROS 2 CDR (aligned from `base`, either byte order) or
/// ROS 1 (packed little endian). Every read past the end is an error naming the field.
struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    base: usize,
    little: bool,
    aligned: bool,
}

impl<'a> Reader<'a> {
    /// A ROS 2 CDR message: its encapsulation header checked, alignment from its end.
    fn cdr(data: &'a [u8]) -> std::result::Result<Self, String> {
        let little = match data {
            [0, 1, _, _, ..] => true,
            [0, 0, _, _, ..] => false,
            [a, b, _, _, ..] => return Err(format!("encapsulation {a:02x} {b:02x} is not CDR (00 00 or 00 01)")),
            _ => return Err(format!("{} bytes, shorter than the 4-byte CDR encapsulation header", data.len())),
        };
        Ok(Reader { data, pos: 4, base: 4, little, aligned: true })
    }

    /// A ROS 1 message.
    fn ros1(data: &'a [u8]) -> Self {
        Reader { data, pos: 0, base: 0, little: true, aligned: false }
    }

    fn take<const N: usize>(&mut self, field: &str) -> std::result::Result<[u8; N], String> {
        if self.aligned {
            let off = (self.pos - self.base) % N;
            if off != 0 {
                self.pos += N - off;
            }
        }
        let bytes = self
            .data
            .get(self.pos..)
            .and_then(|rest| rest.get(..N))
            .ok_or_else(|| format!("cut off at {field} (byte {} of {})", self.pos, self.data.len()))?;
        self.pos += N;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        if !self.little {
            out.reverse();
        }
        Ok(out)
    }

    fn u32(&mut self, field: &str) -> std::result::Result<u32, String> {
        Ok(u32::from_le_bytes(self.take::<4>(field)?))
    }

    fn i32(&mut self, field: &str) -> std::result::Result<i32, String> {
        Ok(i32::from_le_bytes(self.take::<4>(field)?))
    }

    fn i8(&mut self, field: &str) -> std::result::Result<i8, String> {
        Ok(i8::from_le_bytes(self.take::<1>(field)?))
    }

    fn u16(&mut self, field: &str) -> std::result::Result<u16, String> {
        Ok(u16::from_le_bytes(self.take::<2>(field)?))
    }

    fn f64(&mut self, field: &str) -> std::result::Result<f64, String> {
        Ok(f64::from_le_bytes(self.take::<8>(field)?))
    }

    /// A string: `uint32` length, then the bytes (in CDR the length counts a trailing NUL).
    fn string(&mut self, field: &str) -> std::result::Result<String, String> {
        let n = self.u32(field)? as usize;
        let bytes = self
            .data
            .get(self.pos..)
            .and_then(|rest| rest.get(..n))
            .ok_or_else(|| format!("cut off in {field}: {n} bytes claimed, {} left", self.data.len() - self.pos))?;
        self.pos += n;
        let text = if self.aligned { bytes.strip_suffix(&[0]).unwrap_or(bytes) } else { bytes };
        String::from_utf8(text.to_vec()).map_err(|_| format!("{field} is not UTF-8"))
    }

    /// `std_msgs/Header`: the stamp in ns (ROS 2 negative seconds: none) and the frame id.
    fn header(&mut self) -> std::result::Result<(Option<u64>, String), String> {
        let stamp = if self.aligned {
            let sec = self.i32("header.stamp.sec")?;
            let nsec = self.u32("header.stamp.nanosec")?;
            u64::try_from(sec).ok().map(|s| s * 1_000_000_000 + u64::from(nsec))
        } else {
            self.u32("header.seq")?;
            let sec = self.u32("header.stamp.sec")?;
            let nsec = self.u32("header.stamp.nsec")?;
            Some(u64::from(sec) * 1_000_000_000 + u64::from(nsec))
        };
        Ok((stamp, self.string("header.frame_id")?))
    }

    /// `geometry_msgs/Point` (the first field of a `Pose`).
    fn point(&mut self, prefix: &str) -> std::result::Result<[f64; 3], String> {
        Ok([self.f64(&format!("{prefix}.x"))?, self.f64(&format!("{prefix}.y"))?, self.f64(&format!("{prefix}.z"))?])
    }
}

/// `sensor_msgs/NavSatFix`, ROS 2 or ROS 1 (the reader set up for either).
fn nav_sat_fix(mut r: Reader<'_>) -> std::result::Result<Sample, String> {
    let (stamp, frame_id) = r.header()?;
    let status = r.i8("status.status")?;
    r.u16("status.service")?;
    let position = [r.f64("latitude")?, r.f64("longitude")?, r.f64("altitude")?];
    Ok(Sample { stamp, position, frame_id, no_fix: status == -1 })
}

/// `nav_msgs/Odometry`: `header, string child_frame_id, PoseWithCovariance pose {Pose pose, ...}`.
fn odometry(mut r: Reader<'_>) -> std::result::Result<Sample, String> {
    let (stamp, frame_id) = r.header()?;
    r.string("child_frame_id")?;
    let position = r.point("pose.pose.position")?;
    Ok(Sample { stamp, position, frame_id, no_fix: false })
}

/// `geometry_msgs/PoseStamped`: `header, Pose pose`.
fn pose_stamped(mut r: Reader<'_>) -> std::result::Result<Sample, String> {
    let (stamp, frame_id) = r.header()?;
    let position = r.point("pose.position")?;
    Ok(Sample { stamp, position, frame_id, no_fix: false })
}

/// `{sec, nsec}` of a Foxglove JSON message (`nsec` may exceed a second).
#[derive(Deserialize)]
struct JsonTime {
    sec: u64,
    nsec: u64,
}

impl JsonTime {
    fn nanos(&self) -> Option<u64> {
        self.sec.checked_mul(1_000_000_000)?.checked_add(self.nsec)
    }
}

/// A number of a JSON message: `null` is NaN (JSON has no NaN; writers write `null`).
fn number_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// `foxglove.LocationFix`, JSON (latitude and longitude required; altitude default 0).
#[derive(Deserialize)]
struct JsonLocationFix {
    timestamp: Option<JsonTime>,
    #[serde(default)]
    frame_id: String,
    #[serde(deserialize_with = "number_or_nan")]
    latitude: f64,
    #[serde(deserialize_with = "number_or_nan")]
    longitude: f64,
    #[serde(default, deserialize_with = "number_or_nan")]
    altitude: f64,
}

/// `foxglove.Vector3` (`position` of a `foxglove.Pose`), JSON.
#[derive(Deserialize)]
struct JsonVector3 {
    #[serde(deserialize_with = "number_or_nan")]
    x: f64,
    #[serde(deserialize_with = "number_or_nan")]
    y: f64,
    #[serde(deserialize_with = "number_or_nan")]
    z: f64,
}

/// `foxglove.Pose`, JSON.
#[derive(Deserialize)]
struct JsonPose {
    position: JsonVector3,
}

/// `foxglove.PoseInFrame`, JSON.
#[derive(Deserialize)]
struct JsonPoseInFrame {
    timestamp: Option<JsonTime>,
    #[serde(default)]
    frame_id: String,
    pose: JsonPose,
}

/// Decode one message of `schema`; the error says what is wrong with it.
pub fn decode(schema: PositionSchema, data: &[u8]) -> std::result::Result<Sample, String> {
    let proto_err = |e: prost::DecodeError| e.to_string();
    match schema {
        PositionSchema::Ros2NavSatFix => nav_sat_fix(Reader::cdr(data)?),
        PositionSchema::Ros1NavSatFix => nav_sat_fix(Reader::ros1(data)),
        PositionSchema::Ros2Odometry => odometry(Reader::cdr(data)?),
        PositionSchema::Ros1Odometry => odometry(Reader::ros1(data)),
        PositionSchema::Ros2PoseStamped => pose_stamped(Reader::cdr(data)?),
        PositionSchema::Ros1PoseStamped => pose_stamped(Reader::ros1(data)),
        PositionSchema::LocationFixProtobuf => {
            let m = foxglove::messages::LocationFix::decode(data).map_err(proto_err)?;
            Ok(Sample {
                stamp: m.timestamp.map(|t| t.total_nanos()),
                position: [m.latitude, m.longitude, m.altitude],
                frame_id: m.frame_id,
                no_fix: false,
            })
        }
        PositionSchema::PoseInFrameProtobuf => {
            let m = foxglove::messages::PoseInFrame::decode(data).map_err(proto_err)?;
            let p = m.pose.and_then(|p| p.position).ok_or("no pose.position")?;
            Ok(Sample {
                stamp: m.timestamp.map(|t| t.total_nanos()),
                position: [p.x, p.y, p.z],
                frame_id: m.frame_id,
                no_fix: false,
            })
        }
        PositionSchema::LocationFixJson => {
            let m: JsonLocationFix = serde_json::from_slice(data).map_err(|e| e.to_string())?;
            Ok(Sample {
                stamp: m.timestamp.and_then(|t| t.nanos()),
                position: [m.latitude, m.longitude, m.altitude],
                frame_id: m.frame_id,
                no_fix: false,
            })
        }
        PositionSchema::PoseInFrameJson => {
            let m: JsonPoseInFrame = serde_json::from_slice(data).map_err(|e| e.to_string())?;
            let p = m.pose.position;
            Ok(Sample {
                stamp: m.timestamp.and_then(|t| t.nanos()),
                position: [p.x, p.y, p.z],
                frame_id: m.frame_id,
                no_fix: false,
            })
        }
    }
}

/// The fixes of one recording's position channel, sorted by time.
#[derive(Debug, Clone)]
pub struct PositionTrack {
    /// The channel read.
    pub topic: String,
    /// Its schema.
    pub schema: PositionSchema,
    /// The usable fixes, sorted by time (stable: equal times keep their log-time order).
    pub fixes: Vec<Fix>,
    /// The `frame_id`s of the usable fixes.
    pub frame_ids: BTreeSet<String>,
    /// `NavSatFix` messages with `STATUS_NO_FIX`, skipped.
    pub no_fix: usize,
    /// Messages with a NaN or infinite coordinate, skipped.
    pub not_finite: usize,
}

/// The position channel of `kind` in `rec`: the one named `topic`, else the only one.
fn pick_channel(rec: &Recording, kind: PositionKind, topic: Option<&str>) -> Result<(u16, String, PositionSchema)> {
    let err = |reason: String| Error::GroundTruth { path: rec.path().to_path_buf(), reason };
    let channels = rec.channels()?;
    let schema_of = |c: &mcap::Channel| {
        let s = c.schema.as_ref()?;
        PositionSchema::detect(&s.name, &s.encoding, &c.message_encoding).filter(|s| s.kind() == kind)
    };
    if let Some(t) = topic {
        let c = channels
            .values()
            .find(|c| c.topic == t)
            .ok_or_else(|| err(crate::msg![format!("no channel {t:?} ("), Setting::PositionTopic, ")"].worded()))?;
        let schema = schema_of(c).ok_or_else(|| {
            let got = c.schema.as_ref().map_or_else(|| "no schema".to_string(), |s| s.name.clone());
            err(format!(
                "channel {t:?} ({got}, {}) is not a {} position channel: expected {}",
                c.message_encoding,
                kind.name(),
                kind.schemas()
            ))
        })?;
        return Ok((c.id, c.topic.clone(), schema));
    }
    let found: Vec<_> = channels.values().filter_map(|c| schema_of(c).map(|s| (c.id, c.topic.clone(), s))).collect();
    match found.as_slice() {
        [] => Err(err(format!(
            "no position channel for {}:RADIUS: expected a channel with schema {}",
            kind.name(),
            kind.schemas()
        ))),
        [one] => Ok(one.clone()),
        several => {
            let topics: Vec<String> = several.iter().map(|(_, t, _)| format!("{t:?}")).collect();
            Err(err(crate::msg![
                format!("several {} position channels ({}): choose one with ", kind.name(), topics.join(", ")),
                Setting::PositionTopic
            ]
            .worded()))
        }
    }
}

/// Read the position channel of `kind` (named `topic`, else the only one) of `rec`: its usable
/// fixes sorted by time, the skipped ones counted. A message that cannot be decoded, or a
/// channel without a usable fix, is an error naming the recording and the topic.
pub fn read_track(rec: &Recording, kind: PositionKind, topic: Option<&str>) -> Result<PositionTrack> {
    let (id, topic, schema) = pick_channel(rec, kind, topic)?;
    let err = |reason: String| Error::GroundTruth { path: rec.path().to_path_buf(), reason };
    let (messages, notes) = rec.messages(&[id])?;
    for n in &notes {
        log::warn!("{n}");
    }
    let mut track = PositionTrack {
        topic: topic.clone(),
        schema,
        fixes: Vec::new(),
        frame_ids: BTreeSet::new(),
        no_fix: 0,
        not_finite: 0,
    };
    for (k, m) in messages.iter().enumerate() {
        let s = decode(schema, &m.data)
            .map_err(|e| err(format!("{topic:?} message {k}: not a {} message: {e}", schema.describe())))?;
        if s.no_fix {
            track.no_fix += 1;
            continue;
        }
        if s.position.iter().any(|v| !v.is_finite()) {
            track.not_finite += 1;
            continue;
        }
        track.frame_ids.insert(s.frame_id);
        track.fixes.push(Fix { time: stamp_or_log(s.stamp, m.log_time), position: s.position });
    }
    if track.fixes.is_empty() {
        return Err(err(format!(
            "{topic:?} ({}) has no usable position: {} messages, {} without a fix, {} with a NaN or infinite coordinate",
            schema.describe(),
            messages.len(),
            track.no_fix,
            track.not_finite
        )));
    }
    track.fixes.sort_by_key(|f| f.time);
    Ok(track)
}

/// A traversal's kept frames placed on its position track.
#[derive(Debug, Clone)]
pub struct Located {
    /// The track read.
    pub track: PositionTrack,
    /// The position of each kept frame (`None`: beyond the track, or in a gap longer than
    /// [`position::MAX_GAP_NS`]).
    pub positions: Vec<Option<[f64; 3]>>,
}

impl Located {
    /// Frames without a position.
    pub fn unplaced(&self) -> usize {
        self.positions.iter().filter(|p| p.is_none()).count()
    }
}

/// Place the frames stamped `stamps` (ns, one per kept frame) on the position channel of `rec`.
pub fn locate(rec: &Recording, kind: PositionKind, topic: Option<&str>, stamps: &[u64]) -> Result<Located> {
    let track = read_track(rec, kind, topic)?;
    let positions = position::interpolate(kind.space(), &track.fixes, stamps, position::MAX_GAP_NS);
    Ok(Located { track, positions })
}

/// The stamp of each kept frame of a traversal: its image's header stamp, else its log time.
pub fn frame_stamps(traversal: &super::Traversal) -> Vec<u64> {
    traversal.log_times.iter().zip(&traversal.header_times).map(|(&log, &header)| stamp_or_log(header, log)).collect()
}

/// The time a frame or a fix is placed at: its header stamp, else its log time. A stamp of zero
/// counts as none: drivers that do not stamp leave the header zeroed (every fix at t = 0 would
/// leave every frame without a position).
pub fn stamp_or_log(stamp: Option<u64>, log_time: u64) -> u64 {
    stamp.filter(|&t| t != 0).unwrap_or(log_time)
}

/// A checked radius: positive and finite (metres).
pub fn check_radius(radius: f64) -> std::result::Result<f64, String> {
    if radius.is_finite() && radius > 0.0 {
        Ok(radius)
    } else {
        Err(format!("the radius must be a positive number of metres, not {radius}"))
    }
}

/// The ground truth of two located traversals: each query frame's correct references are the
/// reference frames within `radius` metres of it. Poses must share one map frame. Warns (log)
/// of skipped fixes and of frames without a position.
pub fn ground_truth(
    kind: PositionKind,
    radius: f64,
    query: &Located,
    reference: &Located,
    paths: [&Path; 2],
) -> Result<crate::evaluate::GroundTruth> {
    let radius = check_radius(radius)
        .map_err(|e| Error::InvalidSetting(crate::msg![Setting::GroundTruth, format!(" {}: {e}", kind.name())]))?;
    if kind == PositionKind::Pose {
        let (q, r) = (&query.track.frame_ids, &reference.track.frame_ids);
        for (ids, path, topic) in [(q, paths[0], &query.track.topic), (r, paths[1], &reference.track.topic)] {
            if ids.len() > 1 {
                let list: Vec<String> = ids.iter().map(|s| format!("{s:?}")).collect();
                return Err(Error::GroundTruth {
                    path: path.to_path_buf(),
                    reason: format!(
                        "{topic:?} has poses in several frames ({}): they must share one map frame",
                        list.join(", ")
                    ),
                });
            }
        }
        if q != r {
            let one = |ids: &BTreeSet<String>| ids.iter().next().map_or_else(String::new, |s| format!("{s:?}"));
            return Err(Error::GroundTruth {
                path: paths[0].to_path_buf(),
                reason: format!(
                    "the query's poses are in frame {} but the reference's in {}: both traversals must be in one map frame",
                    one(q),
                    one(r)
                ),
            });
        }
    }
    for (side, l) in [("query", query), ("reference", reference)] {
        let t = &l.track;
        if t.no_fix > 0 || t.not_finite > 0 {
            log::warn!(
                "{side} positions {:?}: skipped {} messages without a fix (STATUS_NO_FIX) and {} with a NaN or infinite coordinate",
                t.topic,
                t.no_fix,
                t.not_finite
            );
        }
        let n = l.unplaced();
        if n > 0 {
            log::warn!(
                "{side}: {n} of {} frames have no position (before the first fix, after the last, or in a gap longer than {} s): {}",
                l.positions.len(),
                position::MAX_GAP_NS / 1_000_000_000,
                if side == "query" { "they have no ground truth" } else { "they are no query's correct match" }
            );
        }
    }
    let correct = position::within_radius(kind.space(), &query.positions, &reference.positions, radius);
    Ok(crate::evaluate::GroundTruth { correct })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ros2_header(out: &mut Vec<u8>, sec: i32, nsec: u32, frame: &str) {
        out.extend_from_slice(&[0, 1, 0, 0]);
        out.extend_from_slice(&sec.to_le_bytes());
        out.extend_from_slice(&nsec.to_le_bytes());
        out.extend_from_slice(&(frame.len() as u32 + 1).to_le_bytes());
        out.extend_from_slice(frame.as_bytes());
        out.push(0);
    }

    fn pad(out: &mut Vec<u8>, to: usize) {
        while !(out.len() - 4).is_multiple_of(to) {
            out.push(0);
        }
    }

    #[test]
    fn ros2_nav_sat_fix_by_hand() {
        let mut m = Vec::new();
        ros2_header(&mut m, 12, 500, "gps"); // 4 + 8 + 4 + 4 = 20 bytes
        m.push(0xff); // status -1
        pad(&mut m, 2);
        m.extend_from_slice(&1u16.to_le_bytes());
        pad(&mut m, 8);
        for v in [63.5f64, 10.25, 40.0] {
            m.extend_from_slice(&v.to_le_bytes());
        }
        let s = decode(PositionSchema::Ros2NavSatFix, &m).unwrap();
        assert_eq!(
            s,
            Sample { stamp: Some(12_000_000_500), position: [63.5, 10.25, 40.0], frame_id: "gps".into(), no_fix: true }
        );
        // Every truncation is an error naming the field.
        for cut in 0..m.len() {
            let e = decode(PositionSchema::Ros2NavSatFix, &m[..cut]).unwrap_err();
            assert!(e.contains("cut off") || e.contains("encapsulation"), "{cut}: {e}");
        }
        assert!(decode(PositionSchema::Ros2NavSatFix, &m[..m.len() - 1]).unwrap_err().contains("altitude"));
    }

    #[test]
    fn ros1_pose_stamped_and_big_endian_cdr_odometry() {
        let mut m = Vec::new();
        m.extend_from_slice(&7u32.to_le_bytes());
        m.extend_from_slice(&3u32.to_le_bytes());
        m.extend_from_slice(&9u32.to_le_bytes());
        m.extend_from_slice(&3u32.to_le_bytes());
        m.extend_from_slice(b"map");
        for v in [1.0f64, -2.0, 0.5, 0.0, 0.0, 0.0, 1.0] {
            m.extend_from_slice(&v.to_le_bytes());
        }
        let s = decode(PositionSchema::Ros1PoseStamped, &m).unwrap();
        assert_eq!(s.stamp, Some(3_000_000_009));
        assert_eq!((s.position, s.frame_id.as_str()), ([1.0, -2.0, 0.5], "map"));
        // Odometry, big-endian CDR: header, child_frame_id, then the pose's position at 8 alignment.
        let mut b = vec![0, 0, 0, 0];
        b.extend_from_slice(&5i32.to_be_bytes());
        b.extend_from_slice(&0u32.to_be_bytes());
        b.extend_from_slice(&4u32.to_be_bytes());
        b.extend_from_slice(b"map\0");
        b.extend_from_slice(&10u32.to_be_bytes());
        b.extend_from_slice(b"base_link\0");
        while !(b.len() - 4).is_multiple_of(8) {
            b.push(0);
        }
        for v in [4.0f64, 5.0, 6.0] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        let s = decode(PositionSchema::Ros2Odometry, &b).unwrap();
        assert_eq!((s.stamp, s.position, s.frame_id.as_str()), (Some(5_000_000_000), [4.0, 5.0, 6.0], "map"));
        assert!(decode(PositionSchema::Ros2Odometry, &[1, 2, 3, 4]).unwrap_err().contains("not CDR"));
        // A string claiming more than there is.
        let mut long = b[..12].to_vec();
        long.extend_from_slice(&u32::MAX.to_be_bytes());
        assert!(decode(PositionSchema::Ros2Odometry, &long).unwrap_err().contains("header.frame_id"));
    }

    #[test]
    fn foxglove_json() {
        let s = decode(
            PositionSchema::LocationFixJson,
            br#"{"timestamp": {"sec": 2, "nsec": 5}, "frame_id": "f", "latitude": 1.5, "longitude": null}"#,
        )
        .unwrap();
        assert_eq!(s.stamp, Some(2_000_000_005));
        assert!(s.position[0] == 1.5 && s.position[1].is_nan() && s.position[2] == 0.0);
        assert!(decode(PositionSchema::LocationFixJson, br#"{"longitude": 1}"#).is_err());
        let s = decode(
            PositionSchema::PoseInFrameJson,
            br#"{"frame_id": "map", "pose": {"position": {"x": 1, "y": 2, "z": 3}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}"#,
        )
        .unwrap();
        assert_eq!((s.stamp, s.position), (None, [1.0, 2.0, 3.0]));
    }

    #[test]
    fn radius_checks() {
        assert!(check_radius(5.0).is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(check_radius(bad).is_err(), "{bad}");
        }
    }
}
