//! The checks the fuzz targets run on each input, shared with the stable corpus-replay test
//! (`tests/replay.rs`) so that every corpus file is checked on every CI run, nightly or not.

use lavl_runtime::{Model, Policy};

/// Any bytes into the loader (both paths); whatever loads is stepped with inputs taken from the
/// same bytes, so kernels and policy see fuzzed architectures too. Nothing may panic, both
/// loaders agree, and every action a step returns is finite and within the blob's bounds.
pub fn check_blob(data: &[u8]) {
    // In place: the loader demands 4-byte alignment; copy into u32s to give it that.
    let mut words = vec![0u32; data.len().div_ceil(4)];
    for (i, b) in data.iter().enumerate() {
        words[i / 4] |= u32::from(*b) << (8 * (i % 4));
    }
    let aligned: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    let in_place = Model::from_bytes(&aligned[..data.len()]);

    let Ok(n) = Model::weights_len(data) else {
        assert!(in_place.is_err());
        return;
    };
    let mut storage = vec![0.0f32; n];
    let copied = Model::load_into(data, &mut storage);
    assert_eq!(copied.is_ok(), in_place.is_ok());
    let Ok(model) = copied else { return };

    let m = model.meta();
    let take = |k: usize, salt: usize| -> Vec<f32> {
        (0..k)
            .map(|i| {
                let b = data[(i * 7 + salt) % data.len()];
                // Mostly ordinary values, sometimes NaN or huge.
                match b {
                    0xFF => f32::NAN,
                    0xFE => 1e30,
                    _ => (b as f32 - 128.0) / 16.0,
                }
            })
            .collect()
    };
    let (obs, goal) = (take(m.obs_dim, 1), take(m.goal_dim, 3));
    let mut action = vec![0.0f32; m.action_dim];
    let mut policy = Policy::new(&model).with_replan_every(1 + data[0] as u32 % 4);
    for _ in 0..3 {
        if policy.step(&obs, &goal, &mut action).is_ok() {
            let h = model.header();
            for (a, (lo, hi)) in action
                .iter()
                .zip(h.action_low.iter().zip(h.action_high.iter()))
            {
                assert!(a.is_finite() && lo <= a && a <= hi);
            }
        }
    }
    let _ = policy.value(&obs, &goal);
    let mut phi = vec![0.0f32; m.subgoal_dim];
    let _ = policy.encode_goal(&goal, &mut phi);
}

/// [`check_blob`] on `data` with its CRC recomputed (`lavl_runtime::blob::write::reseal`), so
/// that a mutation is judged by the header and tensor-table checks behind the checksum instead
/// of stopping at it.
pub fn check_resealed(data: &[u8]) {
    let mut sealed = data.to_vec();
    lavl_runtime::blob::write::reseal(&mut sealed);
    check_blob(&sealed);
}

/// Any bytes as an `.npz` archive into `lavl-datafiles` (the reader of datasets, states and
/// trajectories files), and as a bare `.npy` stream: every array is listed, its header read and
/// its data read through every typed accessor. Nothing may panic or allocate beyond what the
/// input can hold; errors are fine.
pub fn check_npz(data: &[u8]) {
    use lavl_datafiles::npy::{Array, Npz};
    let _ = Array::from_npy_bytes("fuzz.npy", data);
    let path = std::path::Path::new("fuzz.npz");
    let Ok(mut npz) = Npz::from_reader(path, std::io::Cursor::new(data)) else {
        return;
    };
    for name in npz.names().to_vec() {
        let shape = npz.shape(&name);
        if let Ok(a) = npz.array(&name) {
            let n: usize = a.shape.iter().product();
            assert_eq!(a.to_f64().len(), n, "{name}: elements match the shape");
            assert_eq!(shape.ok().as_deref(), Some(&a.shape[..]));
        }
        let _ = npz.f32_array(&name, 2);
        let _ = npz.bool_array(&name, 1);
    }
    for dim in [1, 2, 29] {
        if let Ok(rows) = lavl_datafiles::rows::RowsWithGoals::from_npz(&mut npz, dim) {
            for k in 0..rows.len() {
                assert!(rows.observation(k).iter().all(|x| x.is_finite()));
                assert_eq!(rows.goal(k).len(), dim);
            }
        }
    }
}

/// Any bytes as a safetensors checkpoint into `lavl-exporter` (both with and without the value
/// networks): nothing may panic, and whatever exports must be a blob the runtime loads.
pub fn check_checkpoint(data: &[u8]) {
    for with_value in [false, true] {
        let opts = lavl_exporter::ExportOptions {
            with_value,
            ..Default::default()
        };
        if let Ok(export) = lavl_exporter::export(data, &opts) {
            lavl_exporter::validate(&export.blob).expect("an exported blob loads");
            check_blob(&export.blob);
        }
    }
}

/// Any bytes as the text of a `lavl-train --config` file, as TOML and as JSON, with no flags and
/// with flags: nothing may panic; an error names a field or the file; a config that resolves
/// serialises to what it deserialises from, and resolving it again (as a JSON object) gives it
/// back unchanged, so what a run stores in `config.json` reads back as the same run.
pub fn check_config(data: &[u8]) {
    use lavl_train_config::{AgentKind, ConfigError, Format, Overrides, resolve_text};
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let flags = Overrides {
        agent: Some(AgentKind::Hiql),
        steps: Some(7),
        lr: Some(1e-3),
        ..Overrides::default()
    };
    for format in [Format::Toml, Format::Json] {
        for flags in [&Overrides::default(), &flags] {
            match resolve_text(text, format, flags) {
                Ok(r) => {
                    let _ = r.config.validate();
                    let value = serde_json::to_value(&r.config).expect("a Config serialises");
                    let back: lavl_train_config::Config =
                        serde_json::from_value(value.clone()).expect("it deserialises");
                    assert_eq!(back, r.config);
                    let again = resolve_text(&value.to_string(), Format::Json, flags)
                        .expect("a resolved config resolves");
                    assert_eq!(again.config, r.config);
                }
                Err(e) => {
                    let msg = e.to_string();
                    match e {
                        ConfigError::Field { .. } | ConfigError::Unknown { .. } => {
                            assert!(msg.starts_with("config field `"), "{msg}")
                        }
                        ConfigError::Syntax { .. } => {
                            assert!(msg.starts_with("config file "), "{msg}")
                        }
                        ConfigError::Io { .. } => panic!("no file was read: {msg}"),
                    }
                }
            }
        }
    }
}
