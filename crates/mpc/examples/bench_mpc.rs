//! `cargo run --release -p mpc --example bench_mpc`: the MPC benchmark without the CLI.
fn main() {
    let r = mpc::bench::run(&mpc::bench::BenchConfig::default()).expect("benchmark");
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
}
