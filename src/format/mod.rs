//! What semseq's files hold, in one place: the names of the files in an OUT_DIR, the topics,
//! schema names and metadata keys of its recordings ([`names`]), one serde struct per
//! `semseq.*` message ([`messages`]) and the schema texts ([`schemas`]).
//!
//! No I/O here: the writers (`output`) and the readers (`input`) both use these definitions,
//! so a field, a topic or a file name is spelled once. Field order and serialisation are those
//! of the files semseq has always written (the goldens hold them byte for byte).

pub mod messages;
pub mod names;
pub mod schemas;

pub use messages::*;
pub use names::*;
