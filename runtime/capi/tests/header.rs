//! The committed `include/lavl.h` is what cbindgen generates from the current source.

#[test]
fn committed_header_is_current() {
    let generated = include_str!(concat!(env!("OUT_DIR"), "/lavl.h"));
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/include/lavl.h");
    if std::env::var_os("LAVL_BLESS").is_some() {
        std::fs::write(path, generated).unwrap();
    }
    let committed = std::fs::read_to_string(path).unwrap();
    assert!(
        committed == generated,
        "include/lavl.h is stale: run LAVL_BLESS=1 cargo test --release -p lavl-capi --test header"
    );
}
