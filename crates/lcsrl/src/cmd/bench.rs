//! `lcsrl bench <target>`: each target prints a table and writes JSON (`--json FILE`).

use clap::Subcommand;

#[derive(Subcommand)]
pub enum Bench {
    /// One control step of the TriFinger environment (median, p90 ms).
    Env(super::bench_env::EnvArgs),
    /// Violation loss + gradient throughput (transitions per second, one core).
    Lcs(super::bench_lcs::LcsArgs),
    /// LCS-MPC solve time per solver (native, IPOPT) and VJP time, closed loop, H = 5.
    Mpc(super::bench_mpc::MpcArgs),
    /// PDDM: ensemble fit time per iteration and MPPI planning time per step.
    Pddm(super::bench_pddm::PddmArgs),
    // (bench targets: one variant each, e.g. `Env(EnvArgs)`, `Lcs(LcsArgs)`, `Mpc(MpcArgs)`)
}

pub fn run(b: Bench) -> anyhow::Result<()> {
    match b {
        Bench::Env(a) => super::bench_env::run(a),
        Bench::Lcs(a) => super::bench_lcs::run(a),
        Bench::Mpc(a) => super::bench_mpc::run(a),
        Bench::Pddm(a) => super::bench_pddm::run(a),
    }
}
