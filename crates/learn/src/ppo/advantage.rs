//! Advantages: GAE (eq. 5), leave-one-out group baselines, returns-to-go, normalisation.

/// Generalised advantages of one finished episode (eq. 5): δ_t = r_t + γV(x_{t+1}) − V(x_t),
/// A_t = Σ_l (γζ)^l δ_{t+l}. `values` holds V(x_0..x_T) with V(x_T) = 0 for a terminal end.
pub fn gae(rewards: &[f64], values: &[f64], gamma: f64, lambda: f64) -> Vec<f64> {
    assert_eq!(values.len(), rewards.len() + 1, "GAE: need V(x_0..x_T)");
    let mut adv = vec![0.0; rewards.len()];
    let mut acc = 0.0;
    for t in (0..rewards.len()).rev() {
        let delta = rewards[t] + gamma * values[t + 1] - values[t];
        acc = delta + gamma * lambda * acc;
        adv[t] = acc;
    }
    adv
}

/// Leave-one-out baselines over a group's members: for each member j and step t, the mean
/// of the other members' `values[i][t]` (members shorter than t + 1 do not count). `None`
/// where no other member reaches t.
pub fn leave_one_out(values: &[&[f64]]) -> Vec<Vec<Option<f64>>> {
    values
        .iter()
        .enumerate()
        .map(|(j, vj)| {
            (0..vj.len())
                .map(|t| {
                    let others: Vec<f64> = values
                        .iter()
                        .enumerate()
                        .filter(|&(i, vi)| i != j && vi.len() > t)
                        .map(|(_, vi)| vi[t])
                        .collect();
                    (!others.is_empty()).then(|| others.iter().sum::<f64>() / others.len() as f64)
                })
                .collect()
        })
        .collect()
}

/// Discounted returns-to-go G_t = Σ_l γ^l r_{t+l} of one episode.
pub fn returns_to_go(rewards: &[f64], gamma: f64) -> Vec<f64> {
    let mut g = vec![0.0; rewards.len()];
    let mut acc = 0.0;
    for t in (0..rewards.len()).rev() {
        acc = rewards[t] + gamma * acc;
        g[t] = acc;
    }
    g
}

/// Zero mean, unit (population) std; unchanged when fewer than two values.
pub fn normalise(v: &mut [f64]) {
    if v.len() < 2 {
        return;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let std = (v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / n).sqrt();
    for a in v.iter_mut() {
        *a = (*a - mean) / (std + 1e-8);
    }
}
