//! Configuration options declared once. A section's struct derives [`Options`]: each field's
//! doc comment, default and allowed range sit on the field, and `Default`, the range checks
//! (`check_ranges`) and the section's entries of the options reference (`options()`) are
//! generated from them (see `options_derive`). This crate holds what the generated code
//! calls: [`Range`], [`check_real`], [`check_int`], [`OptionInfo`] and [`OptionError`].

pub use options_derive::Options;

// The generated code names this crate `::options`, here too.
extern crate self as options;

/// A value outside its declared range (or otherwise refused): the message names the key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OptionError(pub String);

impl std::fmt::Display for OptionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for OptionError {}

/// The allowed range of a value: [lo, hi], (lo, hi], [lo, hi) or (lo, hi).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    pub lo: f64,
    /// Whether `lo` itself is allowed.
    pub lo_in: bool,
    pub hi: f64,
    pub hi_in: bool,
    /// The value is an integer (the reference says so).
    pub integer: bool,
}

impl Range {
    /// [lo, hi].
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Self::new(lo, true, hi, true)
    }
    /// (lo, hi].
    pub const fn open_closed(lo: f64, hi: f64) -> Self {
        Self::new(lo, false, hi, true)
    }
    /// [lo, hi).
    pub const fn closed_open(lo: f64, hi: f64) -> Self {
        Self::new(lo, true, hi, false)
    }

    const fn new(lo: f64, lo_in: bool, hi: f64, hi_in: bool) -> Self {
        Self {
            lo,
            lo_in,
            hi,
            hi_in,
            integer: false,
        }
    }

    /// Whether `v` is finite and within the range.
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite()
            && (v > self.lo || (self.lo_in && v == self.lo))
            && (v < self.hi || (self.hi_in && v == self.hi))
    }
}

impl std::fmt::Display for Range {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (a, b) = (
            if self.lo_in { '[' } else { '(' },
            if self.hi_in { ']' } else { ')' },
        );
        write!(f, "{a}{}, {}{b}", Num(self.lo), Num(self.hi))
    }
}

/// A number as a person writes it: 1e-14 and 1e9 rather than 0.00000000000001 and
/// 1000000000 (integers up to 10⁶ and plain decimals as they are).
pub struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        if v != 0.0 && v.is_finite() && (v.abs() < 1e-3 || v.abs() > 1e6) {
            write!(f, "{v:e}")
        } else {
            write!(f, "{v}")
        }
    }
}

/// `key = v` must be a finite number in `r`; the error names the key, the value and the range.
pub fn check_real(key: &str, v: f64, r: Range) -> Result<(), OptionError> {
    if r.contains(v) {
        Ok(())
    } else {
        Err(OptionError(format!(
            "{key} = {v}: must be a finite number in {r}"
        )))
    }
}

/// `key = v` must be an integer in [lo, hi]; the error names the key, the value and the range.
pub fn check_int(key: &str, v: u64, lo: u64, hi: u64) -> Result<(), OptionError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(OptionError(format!(
            "{key} = {v}: must be an integer in [{lo}, {hi}]"
        )))
    }
}

/// One option of a section, for the options reference.
#[derive(Clone, Debug, PartialEq)]
pub struct OptionInfo {
    /// `section.field` (the TOML key).
    pub key: &'static str,
    /// The field's Rust type as written.
    pub ty: &'static str,
    /// The field's doc comment, its lines joined.
    pub doc: &'static str,
    /// The declared range (checked by `check_ranges`); `None`: none declared.
    pub range: Option<Range>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A section as a configuration declares one.
    #[derive(Options, Debug, PartialEq)]
    #[options(section = "demo")]
    struct Demo {
        /// A rate,
        /// of two lines.
        #[option(default = 0.5, range = "(0.0, 1.0]")]
        rate: f64,
        /// A count.
        #[option(default = 3, range = "[1, 2 * LIMIT)")]
        count: usize,
        /// Maybe a weight.
        #[option(range = "[0.0, 1e9]")]
        weight: Option<f64>,
        /// A switch, no range.
        #[option(default = true)]
        on: bool,
    }

    const LIMIT: usize = 5;

    #[test]
    fn defaults_checks_and_reference_come_from_the_declaration() {
        let d = Demo::default();
        assert_eq!(
            d,
            Demo {
                rate: 0.5,
                count: 3,
                weight: None,
                on: true
            }
        );
        assert_eq!(d.check_ranges(), Ok(()));
        let e = Demo {
            rate: 0.0,
            ..Demo::default()
        }
        .check_ranges()
        .unwrap_err();
        assert_eq!(e.0, "demo.rate = 0: must be a finite number in (0, 1]");
        let e = Demo {
            rate: f64::NAN,
            ..Demo::default()
        }
        .check_ranges()
        .unwrap_err();
        assert!(e.0.starts_with("demo.rate = NaN"), "{e}");
        // [1, 2·5): the open end as the largest integer inside.
        assert!(Demo {
            count: 9,
            ..Demo::default()
        }
        .check_ranges()
        .is_ok());
        let e = Demo {
            count: 10,
            ..Demo::default()
        }
        .check_ranges()
        .unwrap_err();
        assert_eq!(e.0, "demo.count = 10: must be an integer in [1, 9]");
        let e = Demo {
            count: 0,
            ..Demo::default()
        }
        .check_ranges()
        .unwrap_err();
        assert!(e.0.starts_with("demo.count = 0"), "{e}");
        let e = Demo {
            weight: Some(-1.0),
            ..Demo::default()
        }
        .check_ranges()
        .unwrap_err();
        assert_eq!(e.0, "demo.weight = -1: must be a finite number in [0, 1e9]");
        let o = Demo::options();
        assert_eq!(
            o.iter().map(|i| i.key).collect::<Vec<_>>(),
            ["demo.rate", "demo.count", "demo.weight", "demo.on"]
        );
        assert_eq!(o[0].doc, "A rate, of two lines.");
        assert_eq!(o[0].range, Some(Range::open_closed(0.0, 1.0)));
        assert_eq!(o[1].ty, "usize");
        let r = o[1].range.unwrap();
        assert!(r.integer && r.lo == 1.0 && r.hi == 10.0 && !r.hi_in);
        assert_eq!(o[2].ty, "Option<f64>");
        assert_eq!(o[3].range, None);
    }
}
