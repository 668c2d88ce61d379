//! The `egopose` command line.
fn main() {
    println!("egopose");
}
