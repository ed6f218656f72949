//! `.npz` files written byte by byte as numpy's `savez_compressed` and `sim-harness generate`
//! write them (hand-made npy v1.0 headers, deflate, zip64 headers), not by npyz's writer.

use std::io::Write;
use std::path::Path;

use lavl_trainer::TrainerError;
use lavl_trainer::data::Dataset;

/// One `.npy` stream: a v1.0 header padded to 64 bytes, then little-endian data.
fn npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let shape = match shape {
        [n] => format!("({n},)"),
        dims => format!(
            "({})",
            dims.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn f32s(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn write(path: &Path, arrays: &[(&str, Vec<u8>)]) {
    let mut zw = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
    let opts = zip::write::FileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .large_file(true);
    for (name, bytes) in arrays {
        zw.start_file(format!("{name}.npy"), opts).unwrap();
        zw.write_all(bytes).unwrap();
    }
    zw.finish().unwrap();
}

fn dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("lavl-npz-foreign-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn reads_a_sim_harness_style_file() {
    let d = dir("ok");
    let p = d.join("gen.npz");
    let obs: Vec<f32> = (0..14).map(|v| v as f32 * 0.5).collect();
    let act: Vec<f32> = (0..7).map(|v| -(v as f32)).collect();
    let term = [0u8, 0, 1, 0, 0, 0, 1];
    let buttons: Vec<u8> = (0..14i64).flat_map(|v| v.to_le_bytes()).collect();
    write(
        &p,
        &[
            ("observations", npy("<f4", &[7, 2], &f32s(&obs))),
            ("actions", npy("<f4", &[7, 1], &f32s(&act))),
            ("terminals", npy("|b1", &[7], &term)),
            ("qpos", npy("<f4", &[7, 2], &f32s(&obs))),
            ("qvel", npy("<f8", &[7, 1], &[0u8; 56])),
            ("button_states", npy("<i8", &[7, 2], &buttons)),
        ],
    );
    let data = Dataset::load_npz(&p).unwrap();
    assert_eq!((data.rows(), data.obs_dim, data.action_dim), (7, 2, 1));
    assert_eq!(data.obs(5), &[5.0, 5.5]);
    assert_eq!(data.action(6), &[-6.0]);
    assert_eq!(data.valid_rows, vec![0, 1, 3, 4, 5]);
    assert_eq!(data.final_valid_row, vec![1, 1, 2, 5, 5, 5, 6]);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn visual_uint8_observations_are_refused_naming_the_dtype() {
    let d = dir("u8");
    let p = d.join("visual.npz");
    write(
        &p,
        &[
            ("observations", npy("|u1", &[3, 2], &[0u8; 6])),
            ("actions", npy("<f4", &[3, 1], &f32s(&[0.0; 3]))),
            ("terminals", npy("|b1", &[3], &[0, 0, 1])),
        ],
    );
    let err = Dataset::load_npz(&p).unwrap_err();
    let TrainerError::Dataset { field, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(field, "observations");
    assert!(
        err.to_string().contains("|u1") && err.to_string().contains("float32"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
