//! Terminal output that never panics. Rust ignores SIGPIPE, so `println!` into a closed pipe (`turret report
//! | head`) panics (exit 101). Here, as ripgrep does: a closed stdout ends
//! the command quietly with exit 0 (everything it prints comes after its files are written); a failed
//! write to stderr is dropped, so a closed terminal never stops a run half-way.

use std::io::Write as _;

/// Writes to stdout; exits 0 at once when stdout is a closed pipe.
pub fn stdout(args: std::fmt::Arguments<'_>) {
    let mut out = std::io::stdout().lock();
    // Any other failure (disk full behind a redirect) is the caller's to see in the files it wrote.
    if let Err(e) = out.write_fmt(args).and_then(|_| out.flush())
        && e.kind() == std::io::ErrorKind::BrokenPipe
    {
        std::process::exit(0);
    }
}

/// Writes to stderr, ignoring failures.
pub fn stderr(args: std::fmt::Arguments<'_>) {
    let _ = std::io::stderr().lock().write_fmt(args);
}

/// `println!` that exits 0 on a closed stdout.
macro_rules! outln {
    () => { $crate::out::stdout(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::out::stdout(format_args!("{}\n", format_args!($($arg)*))) };
}

/// `print!` that exits 0 on a closed stdout.
macro_rules! out {
    ($($arg:tt)*) => { $crate::out::stdout(format_args!($($arg)*)) };
}

/// `eprintln!` that never panics.
macro_rules! errln {
    () => { $crate::out::stderr(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::out::stderr(format_args!("{}\n", format_args!($($arg)*))) };
}

/// `eprint!` that never panics.
macro_rules! err {
    ($($arg:tt)*) => { $crate::out::stderr(format_args!($($arg)*)) };
}
