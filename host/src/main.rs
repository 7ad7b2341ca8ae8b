//! The `emr` command-line tool.
fn main() {}
