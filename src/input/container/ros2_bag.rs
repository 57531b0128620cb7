//! A ROS 2 bag directory: its `metadata.yaml` (rosbag2's `BagMetadata`, written by
//! `rosbag2_storage/src/rosbag2_storage/yaml.cpp`; Humble writes version 5, Jazzy 9; before
//! version 4 the listed paths started with the bag directory's own name, so they are looked up
//! beside the directory too),
//! of which semseq reads `storage_identifier` (`mcap` or `sqlite3`), `relative_file_paths`
//! (the split files, in recording order) and the compression fields (bag-level compression is
//! refused). Topic types come from the files themselves (the MCAP schemas, the sqlite3 `topics`
//! table), which carry the same names.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::Source;
use crate::error::{Error, Result};

/// The metadata file of a ROS 2 bag directory.
pub const METADATA: &str = "metadata.yaml";

#[derive(Debug, Deserialize)]
struct Document {
    rosbag2_bagfile_information: Information,
}

#[derive(Debug, Deserialize)]
struct Information {
    #[serde(default)]
    version: u32,
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    compression_format: String,
    #[serde(default)]
    compression_mode: String,
}

/// What `metadata.yaml` says semseq needs: the storage and the split files (relative to the
/// bag directory), in their listed order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMetadata {
    /// `mcap` or `sqlite3`.
    pub storage: String,
    /// The split files, relative to the directory.
    pub files: Vec<String>,
    /// The metadata version (0 when absent).
    pub version: u32,
}

/// Parse the text of a `metadata.yaml`; `path` names it in errors.
pub fn parse_metadata(path: &Path, text: &str) -> Result<BagMetadata> {
    let bad = |reason: String| Error::Bag { path: path.to_path_buf(), reason };
    let doc: Document = serde_yaml::from_str(text).map_err(|e| {
        bad(format!("not a rosbag2 metadata file (expected rosbag2_bagfile_information with storage_identifier): {e}"))
    })?;
    let info = doc.rosbag2_bagfile_information;
    if !info.compression_format.is_empty() || !info.compression_mode.is_empty() {
        return Err(bad(format!(
            "the bag is compressed (compression_format {:?}, compression_mode {:?}); semseq reads uncompressed bags: decompress it with `ros2 bag convert`",
            info.compression_format, info.compression_mode
        )));
    }
    if info.storage_identifier != "mcap" && info.storage_identifier != "sqlite3" {
        return Err(bad(format!(
            "storage_identifier {:?}: semseq reads the storages mcap and sqlite3",
            info.storage_identifier
        )));
    }
    if info.relative_file_paths.is_empty() {
        return Err(bad("relative_file_paths lists no file".into()));
    }
    Ok(BagMetadata { storage: info.storage_identifier, files: info.relative_file_paths, version: info.version })
}

/// The files of the bag directory `dir`, in the order `metadata.yaml` lists them; a listed file
/// that is missing is an error naming it.
pub fn sources(dir: &Path) -> Result<Vec<Source>> {
    let path = dir.join(METADATA);
    let text = std::fs::read_to_string(&path).map_err(|source| Error::Io { path: path.clone(), source })?;
    let meta = parse_metadata(&path, &text)?;
    let mut out = Vec::new();
    for f in &meta.files {
        let mut file: PathBuf = dir.join(f);
        // Versions before 4 list `BAG_DIR/BAG_DIR_0.db3`: relative to the directory's parent.
        if meta.version < 4 && !file.is_file() {
            if let Some(beside) = dir.parent().map(|p| p.join(f)).filter(|p| p.is_file()) {
                file = beside;
            }
        }
        if !file.is_file() {
            return Err(Error::Bag {
                path: file.clone(),
                reason: format!(
                    "the split file listed in {} is missing (or not a file)",
                    crate::display::display_path(&path)
                ),
            });
        }
        out.push(if meta.storage == "mcap" { Source::Mcap(file) } else { Source::Sqlite(file) });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The form rosbag2 Humble writes (version 5; `offered_qos_profiles` a YAML string).
    const HUMBLE: &str = r#"
rosbag2_bagfile_information:
  version: 5
  storage_identifier: sqlite3
  duration:
    nanoseconds: 3000000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 2
  topics_with_message_count:
    - topic_metadata:
        name: /camera
        type: sensor_msgs/msg/Image
        serialization_format: cdr
        offered_qos_profiles: "- history: 3\n  depth: 0\n"
      message_count: 2
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - bag_0.db3
  files:
    - path: bag_0.db3
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 3000000000
      message_count: 2
"#;

    /// The form rosbag2 Jazzy writes (version 9; QoS a list, type hashes, custom data).
    const JAZZY: &str = r#"
rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 3000000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 2
  topics_with_message_count:
    - topic_metadata:
        name: /camera
        type: sensor_msgs/msg/Image
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 10
            reliability: reliable
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
        type_description_hash: RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47
      message_count: 2
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - bag_0.mcap
    - bag_1.mcap
  files:
    - path: bag_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 1000000000
      message_count: 1
  custom_data: ~
  ros_distro: jazzy
"#;

    #[test]
    fn humble_and_jazzy_metadata() {
        let p = Path::new("metadata.yaml");
        assert_eq!(
            parse_metadata(p, HUMBLE).unwrap(),
            BagMetadata { storage: "sqlite3".into(), files: vec!["bag_0.db3".into()], version: 5 }
        );
        assert_eq!(
            parse_metadata(p, JAZZY).unwrap(),
            BagMetadata { storage: "mcap".into(), files: vec!["bag_0.mcap".into(), "bag_1.mcap".into()], version: 9 }
        );
    }

    /// Before version 4 the paths start with the bag directory's name (rosbag2 Foxy-era bags).
    #[test]
    fn old_versions_list_paths_beside_the_directory() {
        let root = std::env::temp_dir().join(format!("semseq-oldbag-{}", std::process::id()));
        let dir = root.join("drive");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("drive_0.db3"), b"").unwrap();
        let meta = HUMBLE.replace("version: 5", "version: 3").replace("- bag_0.db3", "- drive/drive_0.db3");
        std::fs::write(dir.join(METADATA), meta).unwrap();
        let found = sources(&dir).unwrap();
        assert!(matches!(&found[..], [Source::Sqlite(p)] if p == &root.join("drive/drive_0.db3")), "{found:?}");
        // Version 5 with the same list: relative to the directory only, so missing.
        std::fs::write(dir.join(METADATA), HUMBLE.replace("- bag_0.db3", "- drive/drive_0.db3")).unwrap();
        assert!(sources(&dir).unwrap_err().to_string().contains("missing"));
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn bad_metadata() {
        let p = Path::new("metadata.yaml");
        for (text, says) in [
            ("just: text", "not a rosbag2 metadata file"),
            ("rosbag2_bagfile_information:\n  storage_identifier: mcap\n", "lists no file"),
            (&HUMBLE.replace("sqlite3", "rosbag_v2"), "storage_identifier \"rosbag_v2\""),
            (&HUMBLE.replace("compression_format: \"\"", "compression_format: zstd"), "compressed"),
        ] {
            let e = parse_metadata(p, text).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("metadata.yaml"), "{e}");
        }
    }
}
