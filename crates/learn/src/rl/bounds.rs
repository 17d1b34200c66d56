//! `ppo.learn_bounds`: the bounds PPO moves, kept admissible.

use crate::policy::Bounds;

/// The narrowest bounds `ppo.learn_bounds` keeps (m): hi − lo at least this.
pub const MIN_BOUNDS_WIDTH: f64 = 1e-3;

/// `ppo.learn_bounds`: bounds after a step, made admissible: within the robot's
/// ±`action_bound`, hi − lo ≥ [`MIN_BOUNDS_WIDTH`] (about the midpoint), and with `mirror`
/// the average of the box and its reflection (`trifinger::symmetry::mirror_action`), as the
/// tied model's warm-up's trust region is.
pub fn admissible_bounds(lo: &[f64], hi: &[f64], action_bound: f64, mirror: bool) -> Bounds {
    let (mut lo, mut hi) = (lo.to_vec(), hi.to_vec());
    if mirror {
        // The reflection maps component i to ±component π(i); a sign flip swaps lo and hi.
        let n = lo.len();
        let (mut mlo, mut mhi) = (vec![0.0; n], vec![0.0; n]);
        for i in 0..n {
            let mut e = [0.0; trifinger::NU];
            e[i] = 1.0;
            let m = trifinger::symmetry::mirror_action(&e);
            let j = (0..n).find(|&j| m[j] != 0.0).expect("a signed permutation");
            if m[j] > 0.0 {
                (mlo[j], mhi[j]) = (lo[i], hi[i]);
            } else {
                (mlo[j], mhi[j]) = (-hi[i], -lo[i]);
            }
        }
        for i in 0..n {
            lo[i] = 0.5 * (lo[i] + mlo[i]);
            hi[i] = 0.5 * (hi[i] + mhi[i]);
        }
    }
    for i in 0..lo.len() {
        let (l, h) = (lo[i].max(-action_bound), hi[i].min(action_bound));
        if h - l >= MIN_BOUNDS_WIDTH {
            (lo[i], hi[i]) = (l, h);
        } else {
            let c = (0.5 * (l + h)).clamp(
                -action_bound + 0.5 * MIN_BOUNDS_WIDTH,
                action_bound - 0.5 * MIN_BOUNDS_WIDTH,
            );
            (lo[i], hi[i]) = (c - 0.5 * MIN_BOUNDS_WIDTH, c + 0.5 * MIN_BOUNDS_WIDTH);
        }
    }
    Bounds { lo, hi }
}
