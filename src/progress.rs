//! The one place progress is drawn (indicatif on stderr; hidden when stderr is not a terminal):
//! the terminal bars shared by the input edge (decoding frames), the attribute models and the
//! commands (import, sweep).

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps with a message; draws nothing when stderr is not a terminal.
pub fn bar(len: u64, message: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    if let Ok(style) = ProgressStyle::with_template("{msg:40!} [{bar:30}] {pos}/{len} ({eta})") {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(message.to_string());
    pb
}
