// The page (web/, with web/vendor once scripts/setup.sh has copied it there) is embedded in the
// binary by include_dir!, which cannot tell cargo which files it read: say so here, so that
// editing the page rebuilds.
fn main() {
    println!("cargo:rerun-if-changed=../web");
}
