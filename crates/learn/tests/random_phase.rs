//! The random phase's push policy (`warmup.random_policy = "push"`): on the real simulation it
//! moves the object further than uniform random actions, in more than one direction, with
//! actions within the robot's bounds, and the same specs give the same episodes.

use learn::collect::{collect, Behaviour, EpisodeSpec};

fn specs(n: u64) -> Vec<EpisodeSpec> {
    (0..n)
        .map(|k| EpisodeSpec {
            seed: 500 + k,
            goal: None,
            noise_seed: None,
        })
        .collect()
}

/// The object's displacement (x, y) over each episode.
fn displacements(eps: &[learn::buffer::Episode]) -> Vec<[f64; 2]> {
    eps.iter()
        .map(|e| {
            let (a, b) = (&e.states[0], e.states.last().unwrap());
            [b[0] - a[0], b[1] - a[1]]
        })
        .collect()
}

#[test]
fn push_rollouts_move_the_object_in_several_directions_and_repeat() {
    let task = trifinger::Task::builtin("wrench").unwrap();
    let uniform = collect(&task, Behaviour::Random, &specs(6)).unwrap();
    let push = collect(&task, Behaviour::RandomPush, &specs(6)).unwrap();
    let norm = |d: &[f64; 2]| d[0].hypot(d[1]);
    let mean = |ds: &[[f64; 2]]| ds.iter().map(norm).sum::<f64>() / ds.len() as f64;
    let (du, dp) = (displacements(&uniform), displacements(&push));
    assert!(
        mean(&dp) > 2.0 * mean(&du),
        "push {dp:?} against uniform {du:?}"
    );
    // Not one direction: the pushes' directions spread over more than a half-plane.
    let moved: Vec<&[f64; 2]> = dp.iter().filter(|d| norm(d) > 0.005).collect();
    assert!(moved.len() >= 3, "{dp:?}");
    let (sx, sy) = moved.iter().fold((0.0, 0.0), |(x, y), d| {
        (x + d[0] / norm(d), y + d[1] / norm(d))
    });
    assert!(sx.hypot(sy) < 0.8 * moved.len() as f64, "{dp:?}");
    for e in &push {
        for u in &e.actions {
            assert!(u.iter().all(|v| v.abs() <= task.action_bound + 1e-15));
        }
    }
    let again = collect(&task, Behaviour::RandomPush, &specs(6)).unwrap();
    for (a, b) in push.iter().zip(&again) {
        assert_eq!(a.states, b.states);
        assert_eq!(a.actions, b.actions);
    }
}
