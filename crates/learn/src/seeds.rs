//! Seed derivation: every random draw of a run comes from a generator seeded by
//! (run seed, purpose, iteration, index), so results never depend on thread count or on
//! whether the run was resumed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What a derived seed is for (keeps streams of different purposes apart).
#[derive(Clone, Copy, Debug)]
pub enum Purpose {
    Init = 1,
    Rollout = 2,
    Train = 3,
    EvalGoals = 4,
    EvalEpisode = 5,
    Ppo = 6,
    Value = 7,
    /// The exploration noise of a rollout in a group (`ppo.group_size`).
    Noise = 8,
}

/// A seed for `purpose` at iteration `iter`, item `index`.
pub fn derive(seed: u64, purpose: Purpose, iter: u64, index: u64) -> u64 {
    mix(mix(mix(mix(seed) ^ purpose as u64) ^ iter) ^ index)
}

pub fn rng(seed: u64, purpose: Purpose, iter: u64, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive(seed, purpose, iter, index))
}
