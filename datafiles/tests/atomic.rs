//! The atomic write: complete files or the previous one, never a partial one or a stray temp.

use lavl_datafiles::atomic::{temp_path_of, write_atomic, write_atomic_with};

#[test]
fn writes_creates_folders_and_replaces() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a/b/out.bin");
    write_atomic(&p, b"one").unwrap();
    write_atomic(&p, b"two").unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), b"two");
    let names: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().collect();
    assert_eq!(names.len(), 1, "only the target is left: {names:?}");
}

#[test]
fn a_failed_fill_keeps_the_previous_file_and_removes_the_temp() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("out.json");
    write_atomic(&p, b"previous").unwrap();
    let e = write_atomic_with(&p, |w| {
        use std::io::Write;
        w.write_all(b"half")?;
        Err(std::io::Error::other("disk full"))
    })
    .unwrap_err();
    assert_eq!(e.to_string(), "disk full");
    assert_eq!(std::fs::read(&p).unwrap(), b"previous");
    assert!(!temp_path_of(&p).unwrap().exists());
}

#[test]
fn rejects_an_unwritable_folder() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    // A folder that is a file cannot be created or written into, even by root.
    assert!(write_atomic(&file.join("out.bin"), b"y").is_err());
    assert_eq!(std::fs::read(&file).unwrap(), b"x");
}
