//! A process's lines on stderr, each whole in one write(2).
//!
//! Every process of a run shares the launcher's stderr. Rust's stderr is unbuffered, so
//! `eprintln!` writes each piece of its format in its own write(2), and another process's
//! line can land between the pieces ("controller: joint 2plant: joint 2 stopped: …").
//! [`say!`](crate::say) formats the line first and writes it in one call: a pipe takes a
//! write of up to PIPE_BUF (4096) bytes whole, so lines of different processes never mix.
//! A failed write is dropped (a closed terminal must not stop the run's safe stop).

use std::io::Write;

/// Writes one line, `args` and a newline, to stderr in one write.
pub fn line(args: std::fmt::Arguments<'_>) {
    let mut text = std::fmt::format(args);
    text.push('\n');
    let _ = std::io::stderr().lock().write_all(text.as_bytes());
}

/// `eprintln!` in one write(2): see the module's documentation.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::say::line(format_args!($($arg)*))
    };
}
