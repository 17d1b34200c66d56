//! Prints the violation-loss throughput (the core of `lcsrl bench lcs`) as JSON.
fn main() {
    let r = lcs::bench::violation_throughput(&lcs::bench::ThroughputConfig::default()).unwrap();
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
}
