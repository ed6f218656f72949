//! One test per way a blob can be malformed; each checks the exact error variant.

mod common;

use common::{aligned, as_bytes, build};
use lavl_runtime::blob::write::{assemble, assemble_raw, reseal};
use lavl_runtime::blob::{self, DType, Header, MAX_BLOB_BYTES, MAX_DIM, PRELUDE_LEN};
use lavl_runtime::names::{Net, Param};
use lavl_runtime::{LoadError, Model};

fn valid() -> Vec<u8> {
    build(21, 4, 2, &[16, 16], false, true).blob
}

fn load(blob: &[u8]) -> Result<(), LoadError> {
    let mut storage = vec![0.0f32; 1 << 16];
    Model::load_into(blob, &mut storage).map(|_| ())
}

/// Re-encodes a valid blob with an edited header (CRC recomputed).
fn with_header(edit: impl FnOnce(&mut Header)) -> Vec<u8> {
    let b = valid();
    let raw = blob::parse(&b).unwrap();
    let mut h = raw.header.clone();
    edit(&mut h);
    assemble(&h, raw.data).unwrap()
}

#[test]
fn accepts_the_valid_blob() {
    load(&valid()).unwrap();
}

#[test]
fn rejects_empty() {
    assert_eq!(load(&[]), Err(LoadError::Empty));
}

#[test]
fn rejects_truncated_at_every_byte() {
    let b = valid();
    for n in 1..b.len() {
        match load(&b[..n]) {
            Err(LoadError::Truncated {
                expected, found, ..
            }) => {
                assert_eq!(found, n);
                assert!(expected > n);
            }
            other => panic!("prefix of {n} bytes: {other:?}"),
        }
    }
}

#[test]
fn rejects_bad_magic() {
    let mut b = valid();
    b[0] = b'X';
    assert!(matches!(load(&b), Err(LoadError::BadMagic { found }) if found[0] == b'X'));
    assert!(matches!(
        load(b"PK\x03\x04"),
        Err(LoadError::BadMagic { .. })
    ));
}

#[test]
fn rejects_unsupported_version() {
    let mut b = valid();
    b[8] = 9;
    assert_eq!(
        load(&b),
        Err(LoadError::UnsupportedVersion {
            supported: 1,
            found: 9
        })
    );
}

#[test]
fn rejects_non_zero_reserved() {
    let mut b = valid();
    b[11] = 1;
    assert_eq!(load(&b), Err(LoadError::NonZeroReserved { offset: 10 }));
}

#[test]
fn rejects_crc_mismatch() {
    let mut b = valid();
    let last = b.len() - 1;
    b[last] ^= 0x40;
    assert!(matches!(load(&b), Err(LoadError::CrcMismatch { .. })));
}

#[test]
fn rejects_trailing_bytes() {
    let mut b = valid();
    let n = b.len();
    b.push(0);
    assert_eq!(
        load(&b),
        Err(LoadError::TrailingBytes {
            expected: n,
            found: n + 1
        })
    );
}

#[test]
fn rejects_over_the_size_cap() {
    let mut b = valid();
    b[16..20].copy_from_slice(&(MAX_BLOB_BYTES as u32).to_le_bytes());
    assert!(matches!(
        load(&b),
        Err(LoadError::TooLarge { what: "blob", .. })
    ));
    let mut b = valid();
    b[12..16].copy_from_slice(&(1u32 << 20).to_le_bytes());
    assert!(matches!(
        load(&b),
        Err(LoadError::TooLarge { what: "header", .. })
    ));
}

#[test]
fn rejects_malformed_header() {
    let b = valid();
    let raw = blob::parse(&b).unwrap();
    let junk = [0xffu8; 40];
    let bad = assemble_raw(&junk, raw.data).unwrap();
    assert!(matches!(load(&bad), Err(LoadError::MalformedHeader { .. })));
}

#[test]
fn rejects_header_length_mismatch() {
    let b = valid();
    let raw = blob::parse(&b).unwrap();
    let mut header = postcard::to_allocvec(&raw.header).unwrap();
    let n = header.len();
    header.extend_from_slice(&[0, 0, 0]);
    let bad = assemble_raw(&header, raw.data).unwrap();
    assert_eq!(
        load(&bad),
        Err(LoadError::HeaderLength {
            expected: n + 3,
            found: n
        })
    );
}

#[test]
fn rejects_non_zero_padding() {
    let mut b = valid();
    let header_len = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let pad = PRELUDE_LEN + header_len;
    assert!(!pad.is_multiple_of(64), "this blob has header padding");
    b[pad] = 1;
    reseal(&mut b);
    assert_eq!(load(&b), Err(LoadError::NonZeroReserved { offset: pad }));
}

#[test]
fn rejects_non_finite_weights() {
    let b = valid();
    let raw = blob::parse(&b).unwrap();
    let t = raw.header.nets[0].layers[1].bias;
    let at = raw.data_offset + t.offset as usize + 4 * 3;
    for bad in [f32::NAN, f32::INFINITY] {
        let mut b = b.clone();
        b[at..at + 4].copy_from_slice(&bad.to_le_bytes());
        reseal(&mut b);
        assert_eq!(
            load(&b),
            Err(LoadError::NonFiniteWeight {
                net: Net::HighActor,
                layer: 1,
                param: Param::Bias,
                index: 3
            })
        );
    }
}

#[test]
fn rejects_dims_inconsistent_with_networks() {
    let b = with_header(|h| h.obs_dim = 5);
    assert_eq!(
        load(&b),
        Err(LoadError::DimMismatch {
            net: Net::HighActor,
            layer: u8::MAX,
            field: "input_dim",
            expected: 9,
            found: 8
        })
    );
    let b = with_header(|h| h.action_dim = 3);
    assert!(matches!(
        load(&b),
        Err(LoadError::DimMismatch {
            field: "action_low",
            ..
        })
    ));
}

#[test]
fn rejects_tensor_sizes_inconsistent_with_dims() {
    let b = with_header(|h| h.nets[1].layers[0].out_dim = 15);
    assert_eq!(
        load(&b),
        Err(LoadError::TensorSize {
            net: Net::LowActor,
            layer: 0,
            param: Param::Weight,
            expected: 15 * 14,
            found: 16 * 14
        })
    );
    let b = with_header(|h| h.nets[2].layers[0].layer_norm.as_mut().unwrap().gamma.len = 3);
    assert_eq!(
        load(&b),
        Err(LoadError::TensorSize {
            net: Net::Rep,
            layer: 0,
            param: Param::LnGamma,
            expected: 16,
            found: 3
        })
    );
}

#[test]
fn rejects_tensor_out_of_bounds() {
    let b = with_header(|h| h.nets[0].layers[0].bias.offset = 1 << 20);
    assert!(matches!(
        load(&b),
        Err(LoadError::TensorOutOfBounds {
            net: Net::HighActor,
            layer: 0,
            param: Param::Bias,
            ..
        })
    ));
}

#[test]
fn rejects_misaligned_tensor() {
    let b = with_header(|h| h.nets[0].layers[0].weight.offset += 4);
    assert_eq!(
        load(&b),
        Err(LoadError::MisalignedTensor {
            net: Net::HighActor,
            layer: 0,
            param: Param::Weight,
            offset: 4
        })
    );
}

#[test]
fn rejects_unsupported_dtype() {
    // Biases are always f32.
    let b = with_header(|h| h.nets[2].layers[0].bias.dtype = DType::F16);
    assert_eq!(
        load(&b),
        Err(LoadError::UnsupportedDtype {
            net: Net::Rep,
            layer: 0,
            param: Param::Bias,
            expected: "F32",
            found: DType::F16
        })
    );
}

#[test]
fn rejects_i8_weight_without_scales() {
    let b = with_header(|h| h.nets[2].layers[0].weight.dtype = DType::I8);
    assert_eq!(
        load(&b),
        Err(LoadError::BadField {
            field: "weight_scale",
            expected: "present for an I8 weight"
        })
    );
}

#[test]
fn rejects_scales_on_a_float_weight() {
    let b = with_header(|h| {
        let bias = h.nets[0].layers[0].bias;
        h.nets[0].layers[0].weight_scale = Some(bias);
    });
    assert_eq!(
        load(&b),
        Err(LoadError::BadField {
            field: "weight_scale",
            expected: "absent unless the weight is I8"
        })
    );
}

#[test]
fn rejects_wrong_length_i8_scales() {
    let good = build(21, 4, 2, &[16, 16], false, true).blob_as(DType::I8);
    load(&good).unwrap();
    let raw = blob::parse(&good).unwrap();
    let mut h = raw.header.clone();
    h.nets[1].layers[1].weight_scale.as_mut().unwrap().len = 15;
    let b = assemble(&h, raw.data).unwrap();
    assert_eq!(
        load(&b),
        Err(LoadError::TensorSize {
            net: Net::LowActor,
            layer: 1,
            param: Param::WeightScale,
            expected: 16,
            found: 15
        })
    );
}

#[test]
fn rejects_non_finite_half_precision_weights() {
    for (dtype, bits) in [(DType::F16, 0x7c00u16), (DType::BF16, 0xffc0u16)] {
        let mut b = build(21, 4, 2, &[16, 16], false, true).blob_as(dtype);
        load(&b).unwrap();
        let raw = blob::parse(&b).unwrap();
        let w = raw.header.nets[1].layers[0].weight;
        let at = raw.data_offset + w.offset as usize + 2 * 7;
        b[at..at + 2].copy_from_slice(&bits.to_le_bytes());
        reseal(&mut b);
        assert_eq!(
            load(&b),
            Err(LoadError::NonFiniteWeight {
                net: Net::LowActor,
                layer: 0,
                param: Param::Weight,
                index: 7
            }),
            "{dtype:?}"
        );
    }
}

#[test]
fn rejects_missing_network() {
    let b = with_header(|h| {
        h.nets.remove(0);
    });
    assert_eq!(
        load(&b),
        Err(LoadError::MissingNetwork {
            net: Net::HighActor
        })
    );
    let b = with_header(|h| {
        h.nets.remove(2); // rep, while value_state/value_goal remain
    });
    assert_eq!(load(&b), Err(LoadError::MissingNetwork { net: Net::Rep }));
}

#[test]
fn rejects_duplicate_network() {
    let b = with_header(|h| {
        let n = h.nets[1].clone();
        h.nets.push(n).unwrap();
    });
    assert_eq!(
        load(&b),
        Err(LoadError::DuplicateNetwork { net: Net::LowActor })
    );
}

#[test]
fn rejects_layer_norm_on_output_layer() {
    let b = with_header(|h| {
        let ln = h.nets[3].layers[0].layer_norm;
        h.nets[3].layers.last_mut().unwrap().layer_norm = ln;
    });
    assert!(matches!(
        load(&b),
        Err(LoadError::BadField {
            field: "layer_norm",
            ..
        })
    ));
}

#[test]
fn rejects_bad_action_bounds() {
    let b = with_header(|h| h.action_low[1] = 2.0);
    assert_eq!(load(&b), Err(LoadError::BadActionBounds { index: 1 }));
    let b = with_header(|h| h.action_high[0] = f32::NAN);
    assert_eq!(load(&b), Err(LoadError::BadActionBounds { index: 0 }));
}

#[test]
fn rejects_bad_scalar_fields() {
    let b = with_header(|h| h.discount = 1.5);
    assert!(matches!(
        load(&b),
        Err(LoadError::BadField {
            field: "discount",
            ..
        })
    ));
    let b = with_header(|h| h.subgoal_steps = 0);
    assert!(matches!(
        load(&b),
        Err(LoadError::BadField {
            field: "subgoal_steps",
            ..
        })
    ));
}

#[test]
fn rejects_dims_over_capacity() {
    let b = with_header(|h| h.obs_dim = MAX_DIM as u16 + 1);
    assert_eq!(
        load(&b),
        Err(LoadError::Capacity {
            field: "obs_dim",
            max: MAX_DIM,
            found: MAX_DIM + 1
        })
    );
}

#[test]
fn rejects_unaligned_buffer_for_zero_copy() {
    let b = valid();
    let mut shifted = vec![0u8; b.len() + 1];
    shifted[1..].copy_from_slice(&b);
    let words = aligned(&shifted);
    let bytes = &as_bytes(&words, shifted.len())[1..];
    assert_eq!(
        Model::from_bytes(bytes).unwrap_err(),
        LoadError::UnalignedBuffer {
            required: 4,
            found: 1
        }
    );
    // The same bytes load by copy.
    let mut storage = vec![0.0f32; Model::weights_len(bytes).unwrap()];
    Model::load_into(bytes, &mut storage).unwrap();
}

#[test]
fn rejects_storage_too_small() {
    let b = valid();
    let need = Model::weights_len(&b).unwrap();
    let mut storage = vec![0.0f32; need - 1];
    assert_eq!(
        Model::load_into(&b, &mut storage).unwrap_err(),
        LoadError::StorageTooSmall {
            expected: need,
            found: need - 1
        }
    );
}

#[test]
fn every_error_message_names_expected_and_found() {
    let b = valid();
    let cases = [
        load(&b[..10]).unwrap_err(),
        load(&with_header(|h| h.obs_dim = 5)).unwrap_err(),
        load(&with_header(|h| h.nets[0].layers[0].weight.offset += 4)).unwrap_err(),
    ];
    for e in cases {
        let s = e.to_string();
        assert!(s.contains("expected") && s.contains("found"), "{s}");
    }
}
