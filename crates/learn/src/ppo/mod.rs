//! PPO through the LCS-MPC (paper §III-D, §IV; docs/reference.md §4–5): generalised advantages (eq. 5),
//! the clipped surrogate (eq. 4) and its gradient with respect to θ = [Θ, log σ] (eq. 8),
//! where dμ/dΘ is the MPC's vector–Jacobian product (implicit function theorem, `mpc::sens`).
//!
//! Every evaluation of the loss re-solves the MPC of every sample at the current Θ, from the
//! sample's own warm start or cold (never from what a thread solved before, so a sample's μ
//! does not depend on the thread count); samples are processed in parallel and reduced in
//! their order, so results are thread-count free. Samples of earlier iterations can join an
//! update (GePPO's sample reuse, `ppo.reuse_iters`), their clip range centred at π_θk/π_old.
//!
//! - [`settings`]: the `[ppo]` section and its validation;
//! - [`advantage`]: GAE (eq. 5), group baselines, returns-to-go, normalisation;
//! - [`loss`]: the samples, the MPC they are re-solved with, L_PPO (eq. 4) and its gradient
//!   (eq. 8);
//! - [`natural`]: the Fisher matrix and the natural step (`optimizer = "natural"`).

pub mod advantage;
pub mod loss;
pub mod natural;
pub mod settings;

pub use advantage::{gae, leave_one_out, normalise, returns_to_go};
pub use loss::{clip_grad_norm, ppo_loss, ppo_loss_and_solutions, MpcContext, PpoLoss, Sample};
pub use natural::{fisher, natural_step, Fisher};
pub use settings::{Advantage, Optimizer, PpoSettings, Resolve, MAX_REUSE_ITERS};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_natural_step_refuses_what_it_does_not_do() {
        let mut s = PpoSettings {
            optimizer: Optimizer::Natural,
            ..Default::default()
        };
        assert!(s.validate().is_ok());
        s.beta = 0.5;
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.beta") && e.contains("natural"), "{e}");
        s.beta = 1.0;
        s.reuse_iters = 2;
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.reuse_iters"), "{e}");
        s.reuse_iters = 0;
        s.natural_kl = 0.0;
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.natural_kl"), "{e}");
    }

    #[test]
    fn lr_blocks_names_unknown_blocks_and_bad_rates() {
        let mut s = PpoSettings::default();
        s.lr_blocks.insert("d".into(), 3e-5);
        assert!(s.validate().is_ok());
        s.lr_blocks.insert("Q".into(), 1e-4);
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.lr_blocks") && e.contains("\"Q\""), "{e}");
        s.lr_blocks.remove("Q");
        s.lr_blocks.insert("A".into(), 0.0);
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("ppo.lr_blocks.A"), "{e}");
    }

    #[test]
    fn gae_matches_a_hand_computed_case() {
        // r = [1, 2, 3], V = [0.5, 1.0, 1.5, 0], γ = 0.9, ζ = 0.8 (γζ = 0.72):
        // δ2 = 3 − 1.5 = 1.5; δ1 = 2 + 0.9·1.5 − 1 = 2.35; δ0 = 1 + 0.9·1 − 0.5 = 1.4
        // A2 = 1.5; A1 = 2.35 + 0.72·1.5 = 3.43; A0 = 1.4 + 0.72·3.43 = 3.8696
        let a = gae(&[1.0, 2.0, 3.0], &[0.5, 1.0, 1.5, 0.0], 0.9, 0.8);
        let expect = [3.8696, 3.43, 1.5];
        for (x, e) in a.iter().zip(expect) {
            assert!((x - e).abs() < 1e-12, "{a:?}");
        }
        // ζ = 1, V = 0: the discounted return-to-go.
        let a = gae(&[1.0, 1.0], &[0.0, 0.0, 0.0], 0.5, 1.0);
        assert_eq!(a, vec![1.5, 1.0]);
    }

    #[test]
    fn leave_one_out_and_returns_to_go_of_hand_computed_cases() {
        assert_eq!(returns_to_go(&[1.0, 2.0, 3.0], 0.5), vec![2.75, 3.5, 3.0]);
        let a = [1.0, 2.0];
        let b = [3.0, 4.0];
        let c = [5.0];
        let l = leave_one_out(&[&a, &b, &c]);
        assert_eq!(l[0], vec![Some(4.0), Some(4.0)]);
        assert_eq!(l[1], vec![Some(3.0), Some(2.0)]);
        assert_eq!(l[2], vec![Some(2.0)]);
        assert_eq!(leave_one_out(&[&a]), vec![vec![None, None]]);
    }

    #[test]
    fn normalise_gives_zero_mean_unit_std() {
        let mut v = vec![1.0, 2.0, 3.0, 10.0];
        normalise(&mut v);
        let m = v.iter().sum::<f64>() / 4.0;
        let s = (v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / 4.0).sqrt();
        assert!(m.abs() < 1e-12 && (s - 1.0).abs() < 1e-6);
    }

    #[test]
    fn clip_grad_norm_rescales_only_above_the_limit() {
        let mut a = vec![3.0];
        let mut b = vec![4.0];
        let n = clip_grad_norm(&mut [&mut a, &mut b], 0.5);
        assert_eq!(n, 5.0);
        assert!((a[0] - 0.3).abs() < 1e-12 && (b[0] - 0.4).abs() < 1e-12);
        let mut c = vec![0.1];
        clip_grad_norm(&mut [&mut c], 0.5);
        assert_eq!(c, vec![0.1]);
    }

    #[test]
    fn settings_validate_names_the_key() {
        let s = PpoSettings {
            clip: -1.0,
            ..Default::default()
        };
        assert!(s.validate().unwrap_err().to_string().contains("ppo.clip"));
        assert!(PpoSettings::default().validate().is_ok());
        let learned = |f: fn(&mut PpoSettings)| {
            let mut s = PpoSettings {
                learn_bounds: true,
                ..Default::default()
            };
            f(&mut s);
            s.validate().map_err(|e| e.to_string())
        };
        assert!(learned(|_| {}).is_ok());
        assert!(learned(|s| s.bounds_widen_iters = 5)
            .unwrap_err()
            .contains("ppo.bounds_widen_iters"));
        assert!(learned(|s| s.grad_barrier = 1e-3)
            .unwrap_err()
            .contains("ppo.grad_barrier"));
        assert!(learned(|s| s.bounds_lr = 0.0)
            .unwrap_err()
            .contains("ppo.bounds_lr"));
    }
}
