//! Stage 0, the input edge: an MCAP recording -> the frames of one traversal.
//!
//! Finds the image channel (automatically when there is exactly one) and the
//! `semseq.SceneAttributes` channel, reads their messages in log-time order, decodes and
//! preprocesses the frames in parallel, and pairs every attribute vector with the image of the
//! same log time (else of the same header time). Only this module knows MCAP on the way in:
//!
//! - [`container`]: what the user named (MCAP files, ROS 2 bag directories, ROS 1 bags, a time
//!   window) and the one opener of a user's recording ([`open_input`]);
//! - [`recording`]: the container ([`Recording`]: mmap, chunk-size guard, summary, streaming,
//!   metadata), a whole-recording copy ([`recording::for_each_part`]) and the header's writing
//!   library ([`header_library`]);
//! - [`traversal`]: the frames of a traversal ([`read_traversal`]) and the image channel choice
//!   ([`image_messages`], [`read_image_messages`]);
//! - [`attributes`]: the attribute channel ([`Attributes`], [`read_attribute_file`]);
//! - [`descriptors`]: per-frame descriptors from a `semseq.Descriptor` channel or a `.npy` file;
//! - [`survey`]: what `semseq info` reports of a recording's records ([`survey::Survey`]);
//! - [`image`]: decoding one image message; [`ground_truth`]: the ground-truth files;
//!   [`positions`]: position channels (GNSS fixes, poses) for position ground truth;
//!   [`outdir`]: reading a finished run's output directory back; [`segments`]: a given
//!   segmentation file.

pub mod attributes;
pub mod container;
pub mod descriptors;
pub mod ground_truth;
pub mod image;
pub mod outdir;
pub mod positions;
pub mod recording;
pub mod segments;
pub mod survey;
pub mod traversal;
pub mod video;

pub use attributes::{read_attribute_file, Attributes};
pub use container::{open_input, InputSpec, TimeWindow};
pub use recording::{check_regular_file, header_library, RawMessage, Recording, MCAP_MAGIC};
pub use traversal::{
    image_messages, read_image_messages, read_recording, read_traversal, ImageMessages, ReadOptions, SkippedFrame,
    SourceCrop, Traversal,
};
