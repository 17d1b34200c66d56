//! Parsers of numeric command-line options: each refuses a value outside its range (zero,
//! negative, not a number, too large) before any work, and clap's message names the option,
//! the value and the range.

use clap::builder::RangedU64ValueParser;

/// A count in `lo..=hi` (clap refuses anything else, naming the option and the range).
pub fn count(lo: u64, hi: u64) -> RangedU64ValueParser<usize> {
    RangedU64ValueParser::<usize>::new().range(lo..=hi)
}

/// Milliseconds of a GIF frame: 1 ms to 10 s.
pub fn frame_ms() -> RangedU64ValueParser<u32> {
    RangedU64ValueParser::<u32>::new().range(1..=10_000)
}

/// A finite number in [0, 1e3] (a relative noise).
pub fn noise(s: &str) -> Result<f64, String> {
    real(s, 0.0, 1e3)
}

/// Minutes of data: a finite number in (0, 1e4].
pub fn minutes(s: &str) -> Result<f64, String> {
    let v = real(s, 0.0, 1e4)?;
    if v == 0.0 {
        return Err("0 is not in (0, 10000]".into());
    }
    Ok(v)
}

fn real(s: &str, lo: f64, hi: f64) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number"))?;
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} is not in [{lo}, {hi}]"))
    }
}

/// The most goals, steps, episodes or samples one command may ask for.
pub const MAX_COUNT: u64 = 1_000_000;
