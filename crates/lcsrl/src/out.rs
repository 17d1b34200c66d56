//! Printing that survives a closed stream: `lcsrl eval | head`, or a `tee` that died under a
//! grid. `println!` panics when stdout is gone ("failed printing to stdout", exit 101, and the
//! grid aborted with it); [`outln!`](crate::outln) and [`errln!`](crate::errln) drop what cannot
//! be written and the work goes on: a run's results are in its files, not on its terminal.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

static STDOUT_GONE: AtomicBool = AtomicBool::new(false);

thread_local! {
    /// This thread's stdout is silenced ([`quietly`]).
    static QUIET: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with this thread's [`outln!`](crate::outln) output dropped (a caller that takes
/// the result from the returned value or a file, such as the Python package's `evaluate`).
pub fn quietly<T>(f: impl FnOnce() -> T) -> T {
    let before = QUIET.with(|q| q.replace(true));
    let out = f();
    QUIET.with(|q| q.set(before));
    out
}
static STDERR_GONE: AtomicBool = AtomicBool::new(false);

/// Writes to stdout; after the first failed write (a closed pipe), drops everything.
pub fn stdout(args: std::fmt::Arguments) {
    if QUIET.with(|q| q.get()) {
        return;
    }
    write_to(&mut std::io::stdout().lock(), &STDOUT_GONE, args)
}

/// Writes to stderr; after the first failed write, drops everything.
pub fn stderr(args: std::fmt::Arguments) {
    write_to(&mut std::io::stderr().lock(), &STDERR_GONE, args)
}

fn write_to(w: &mut impl Write, gone: &AtomicBool, args: std::fmt::Arguments) {
    if gone.load(Ordering::Relaxed) {
        return;
    }
    if w.write_fmt(args).and_then(|()| w.flush()).is_err() {
        gone.store(true, Ordering::Relaxed);
    }
}

/// Whether a write to stdout has failed (the reader went away).
pub fn stdout_gone() -> bool {
    STDOUT_GONE.load(Ordering::Relaxed)
}

/// `println!` that never panics (see the module).
#[macro_export]
macro_rules! outln {
    () => { $crate::out::stdout(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::out::stdout(format_args!("{}\n", format_args!($($arg)*))) };
}

/// `print!` that never panics.
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => { $crate::out::stdout(format_args!($($arg)*)) };
}

/// `eprintln!` that never panics.
#[macro_export]
macro_rules! errln {
    () => { $crate::out::stderr(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::out::stderr(format_args!("{}\n", format_args!($($arg)*))) };
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A writer whose reader has gone.
    struct Closed(usize);
    impl Write for Closed {
        fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
            self.0 += 1;
            Err(std::io::ErrorKind::BrokenPipe.into())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_closed_stream_is_written_once_then_dropped_without_a_panic() {
        let gone = AtomicBool::new(false);
        let mut w = Closed(0);
        write_to(&mut w, &gone, format_args!("a {}\n", 1));
        assert!(gone.load(Ordering::Relaxed));
        write_to(&mut w, &gone, format_args!("b\n"));
        assert_eq!(w.0, 1);
    }
}
