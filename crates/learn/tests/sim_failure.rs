//! A rollout in which MuJoCo becomes unstable stops there, flagged, instead of aborting the
//! run: training drops it, evaluation counts it as a failure.

use learn::collect::{collect, drop_sim_failures, Behaviour, EpisodeSpec};
use learn::eval::summarise;

/// The cube task with a far too large timestep for its stiff OSC: explicit Euler diverges.
fn unstable_task() -> trifinger::Task {
    let mut task = trifinger::Task::builtin("cube").unwrap();
    task.physics.timestep = 0.05;
    task.physics.substeps = 2;
    task
}

#[test]
fn an_unstable_simulation_ends_the_episode_flagged_not_the_run() {
    let task = unstable_task();
    let specs: Vec<EpisodeSpec> = (0..4)
        .map(|k| EpisodeSpec {
            seed: 100 + k,
            goal: None,
            noise_seed: None,
        })
        .collect();
    let eps = collect(&task, Behaviour::Random, &specs).expect("collection survives");
    let failed: Vec<_> = eps.iter().filter(|e| e.sim_failed).collect();
    assert!(!failed.is_empty(), "the test task should be unstable");
    for e in &failed {
        assert!(!e.success);
        assert!(e.len() < task.episode_len);
        assert_eq!(e.states.len(), e.len() + 1);
        assert!(e.final_pos_err.is_finite() && e.final_yaw_err.is_finite());
        assert!(e.states.iter().flatten().all(|v| v.is_finite()));
    }
    let n_failed = failed.len();
    let r = summarise(&eps);
    assert_eq!(r.sim_failures, n_failed);
    assert!(r.mean_pos_err.is_finite());
    let n = eps.len();
    let (kept, dropped) = drop_sim_failures(eps);
    assert_eq!(dropped, n_failed);
    assert_eq!(kept.len() + dropped, n);
    assert!(kept.iter().all(|e| !e.sim_failed));

    // The stable task's episodes are unaffected and serialise without the flag.
    let ok = collect(
        &trifinger::Task::builtin("cube").unwrap(),
        Behaviour::Random,
        &specs[..1],
    )
    .unwrap();
    assert!(!ok[0].sim_failed && ok[0].len() == 20);
    assert!(!serde_json::to_string(&ok[0])
        .unwrap()
        .contains("sim_failed"));
}
