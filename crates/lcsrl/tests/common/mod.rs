//! Helpers of the kill-and-resume tests (`train.rs`, `experiment.rs`): kills at seeded random
//! moments, retried at halved moments when none hit a live process.

use std::process::{Command, Stdio};
use std::time::Duration;

/// A seeded generator of uniform numbers in [0, 1) (xorshift64): the same kill moments on
/// every run of a test.
pub fn uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Spawns `c` with its output discarded, sleeps `at` and kills it (SIGKILL) if it still runs,
/// then waits for it: true when the kill hit a live process.
pub fn kill_after(c: &mut Command, at: Duration) -> bool {
    let mut child = c
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(at);
    let hit = matches!(child.try_wait(), Ok(None));
    if hit {
        let _ = child.kill();
    }
    let _ = child.wait();
    hit
}

/// Calls `attempt(k, moments)` with `cuts` halved k times, k = 0, 1, 2, 3, until it returns
/// `Some` (at least one of its kills hit a live process). A run can end sooner than the timed
/// one (a warm cache, a quieter machine), every kill then landing after its end; halving the
/// moments makes the comparison that follows always follow at least one real kill.
pub fn until_a_kill_hits<T>(
    cuts: &[Duration],
    what: &str,
    mut attempt: impl FnMut(i32, &[Duration]) -> Option<T>,
) -> T {
    let mut tried = vec![];
    for k in 0..4 {
        let moments: Vec<Duration> = cuts.iter().map(|c| c.mul_f64(0.5f64.powi(k))).collect();
        if let Some(t) = attempt(k, &moments) {
            return t;
        }
        tried.push(moments);
    }
    panic!("{what}: no kill hit a live run ({tried:?})")
}
