//! A rosbag2 sqlite3 file (`.db3`; rosbag2_storage_default_plugins, `sqlite_storage.cpp`): the
//! `topics` table (`id`, `name`, `type`, `serialization_format`, ...) and the `messages` table
//! (`id`, `topic_id`, `timestamp` = receive time in ns, `data` = the serialized message). Each
//! topic becomes a channel with schema name = its `type` (e.g. `sensor_msgs/msg/Image`), schema
//! encoding `ros2msg` and message encoding = its `serialization_format` (`cdr`); the schema data
//! is the `message_definitions` table's text (rosbag2 Jazzy and later) when the file has one,
//! else empty (semseq decodes by schema name). The timestamp is the log time and the publish
//! time; the sequence is 0. Opened read only, never modified.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use rusqlite::{Connection, OpenFlags};

use super::merge::{ChannelDef, Collector};
use crate::error::{Error, Result};

/// Add the topics and messages of the sqlite3 bag file at `path`.
pub fn read(c: &mut Collector, path: &Path) -> Result<()> {
    let bad = |reason: String| Error::Bag { path: path.to_path_buf(), reason };
    let sql = |e: rusqlite::Error| bad(format!("not a readable rosbag2 sqlite3 file: {e}"));
    crate::files::check_regular_file(path)?;
    let db = Connection::open_with_flags(path, OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX)
        .map_err(sql)?;
    let definitions = definitions(&db).map_err(sql)?;
    let mut topics: HashMap<i64, u16> = HashMap::new();
    {
        let mut st = db.prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id").map_err(sql)?;
        let rows = st
            .query_map([], |r| {
                Ok((r.get::<_, i64>(0)?, r.get::<_, String>(1)?, r.get::<_, String>(2)?, r.get::<_, String>(3)?))
            })
            .map_err(sql)?;
        for row in rows {
            let (id, topic, ty, format) = row.map_err(sql)?;
            let (encoding, data) = definitions.get(&ty).cloned().unwrap_or_else(|| ("ros2msg".into(), Vec::new()));
            let def = ChannelDef {
                topic,
                schema_name: ty,
                schema_encoding: encoding,
                schema_data: data,
                message_encoding: format,
                metadata: BTreeMap::new(),
            };
            topics.insert(id, c.channel(def, path)?);
        }
    }
    let mut st = db.prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id").map_err(sql)?;
    let rows =
        st.query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?, r.get::<_, Vec<u8>>(2)?))).map_err(sql)?;
    for row in rows {
        let (topic, time, data) = row.map_err(sql)?;
        let Some(&channel) = topics.get(&topic) else {
            return Err(bad(format!("a message has topic_id {topic}, which the topics table does not list")));
        };
        let time = u64::try_from(time).map_err(|_| bad(format!("a message has a negative timestamp ({time} ns)")))?;
        c.message(channel, time, time, 0, data);
    }
    Ok(())
}

/// `message_definitions` rows (type -> (encoding, text)), when the table exists.
fn definitions(db: &Connection) -> rusqlite::Result<HashMap<String, (String, Vec<u8>)>> {
    let exists: i64 = db.query_row(
        "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = 'message_definitions'",
        [],
        |r| r.get(0),
    )?;
    let mut out = HashMap::new();
    if exists == 0 {
        return Ok(out);
    }
    let mut st = db.prepare("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")?;
    let rows = st.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?, r.get::<_, String>(2)?)))?;
    for row in rows {
        let (ty, encoding, text) = row?;
        // rosbag2 writes encoding "unknown" (and no text) for a type whose definition it lacked.
        if !encoding.is_empty() && encoding != "unknown" && !text.is_empty() {
            out.insert(ty, (encoding, text.into_bytes()));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::container::{open_path, Source};

    /// A file with the tables rosbag2 Humble creates (`sqlite_storage.cpp`: no
    /// `message_definitions` table): the channels take their schema names from `topics.type`,
    /// the schema text is empty, the messages keep their bytes and timestamps. A regression
    /// check of the reader on the Humble layout (the Jazzy one is in tests/integration/bags.rs).
    #[test]
    fn a_humble_layout_file() {
        let dir = std::env::temp_dir().join(format!("semseq-sqlite-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("humble_0.db3");
        let _ = std::fs::remove_file(&path);
        {
            let db = Connection::open(&path).unwrap();
            db.execute_batch(
                "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, \
                 serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
                 CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, \
                 timestamp INTEGER NOT NULL, data BLOB NOT NULL);
                 INSERT INTO topics VALUES (1, '/fix', 'sensor_msgs/msg/NavSatFix', 'cdr', '');
                 INSERT INTO topics VALUES (2, '/unused', 'std_msgs/msg/String', 'cdr', '');
                 INSERT INTO messages VALUES (1, 1, 2000, x'0102');
                 INSERT INTO messages VALUES (2, 1, 1000, x'03');",
            )
            .unwrap();
        }
        assert_eq!(crate::input::container::expand(&path).unwrap(), vec![Source::Sqlite(path.clone())]);
        let rec = open_path(&path).unwrap();
        let channels = rec.channels().unwrap();
        let by_topic = |t: &str| channels.values().find(|c| c.topic == t).cloned().unwrap();
        let fix = by_topic("/fix");
        let schema = fix.schema.as_ref().unwrap();
        assert_eq!(
            (schema.name.as_str(), schema.encoding.as_str(), schema.data.len()),
            ("sensor_msgs/msg/NavSatFix", "ros2msg", 0)
        );
        assert_eq!(fix.message_encoding, "cdr");
        assert_eq!(by_topic("/unused").schema.as_ref().unwrap().name, "std_msgs/msg/String");
        let (messages, _) = rec.messages(&[fix.id]).unwrap();
        let got: Vec<(u64, Vec<u8>)> = messages.into_iter().map(|m| (m.log_time, m.data)).collect();
        assert_eq!(got, vec![(1000, vec![3]), (2000, vec![1, 2])]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
