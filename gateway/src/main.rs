//! `asv-gateway`: placeholder while the crate's dependency tree is prepared.
fn main() {}
