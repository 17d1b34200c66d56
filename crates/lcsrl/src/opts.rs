//! Parsers of numeric command-line options: each refuses a value outside its range (zero,
//! negative, not a number, too large) before any work, and clap's message names the option,
//! the value and the range.

use clap::builder::RangedU64ValueParser;

/// A count in `lo..=hi` (clap refuses anything else, naming the option and the range).
pub fn count(lo: u64, hi: u64) -> RangedU64ValueParser<usize> {
    RangedU64ValueParser::<usize>::new().range(lo..=hi)
}

/// A run's seed: at most 2⁶³ − 1 (a configuration file writes it as a TOML integer).
pub fn run_seed() -> clap::builder::RangedU64ValueParser<u64> {
    clap::builder::RangedU64ValueParser::<u64>::new().range(0..=i64::MAX as u64)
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

/// The largest seed a grid takes (seeds are written into configurations as TOML integers).
pub const MAX_SEED: u64 = 1_000_000;

/// A set of seeds: `N` (seeds 1..=N), `A-B` (A..=B), or a comma-separated list of either
/// (`1-5,8`); each seed at least 1 and at most [`MAX_SEED`], none twice, in the given order.
/// The seed protocol (docs/seeds.md): tuning seeds 101 and up, reported seeds 1-10.
pub fn seed_set(s: &str) -> Result<Seeds, String> {
    let num = |t: &str| -> Result<u64, String> {
        let v: u64 = t
            .trim()
            .parse()
            .map_err(|_| format!("{t:?} is not a seed (a whole number)"))?;
        if v == 0 || v > MAX_SEED {
            return Err(format!("seed {v} is outside 1..={MAX_SEED}"));
        }
        Ok(v)
    };
    let parts: Vec<&str> = s.split(',').collect();
    let mut seeds: Vec<u64> = Vec::new();
    for p in &parts {
        let range = match p.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!("{p:?}: the range's first seed is above its last"));
                }
                a..=b
            }
            // A lone number is a count (1..=N) only when it is the whole value.
            None if parts.len() == 1 => 1..=num(p)?,
            None => {
                let v = num(p)?;
                v..=v
            }
        };
        if range.clone().count() > 1000 {
            return Err(format!("{p:?}: more than 1000 seeds"));
        }
        for v in range {
            if seeds.contains(&v) {
                return Err(format!("seed {v} is given twice"));
            }
            seeds.push(v);
        }
    }
    if seeds.len() > 1000 {
        return Err("more than 1000 seeds".into());
    }
    Ok(Seeds(seeds))
}

/// The seeds of `--seeds` (see [`seed_set`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Seeds(pub Vec<u64>);

#[cfg(test)]
mod seed_tests {
    use super::seed_set;

    #[test]
    fn seed_sets_are_counts_ranges_and_lists() {
        assert_eq!(seed_set("3").unwrap().0, vec![1, 2, 3]);
        assert_eq!(seed_set("101-104").unwrap().0, vec![101, 102, 103, 104]);
        assert_eq!(seed_set("1-2,7,9-10").unwrap().0, vec![1, 2, 7, 9, 10]);
        assert_eq!(seed_set("5,3").unwrap().0, vec![5, 3]);
        for bad in [
            "0", "", "a", "4-2", "1-3,2", "1,0", "-3", "1-", "2000000", "1-5000",
        ] {
            assert!(seed_set(bad).is_err(), "{bad:?} accepted");
        }
    }
}
