//! The C ABI's status codes for every misuse it can detect.

use std::ffi::CStr;
use std::ptr;

use lavl::*;
use lavl_runtime::random::RandomArch;

/// One cache line: handle memory is allocated in these.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line([u8; 64]);

/// Handle memory with the alignment the ABI asks for (a cache line: the step's activation
/// buffers are line-aligned).
fn handle_mem() -> Vec<Line> {
    assert!(lavl_handle_align() <= 64);
    vec![Line([0; 64]); lavl_handle_size().div_ceil(64)]
}

fn load(
    blob: &[u8],
    storage: Option<&mut [f32]>,
    mem: &mut [Line],
) -> (LavlStatus, *mut LavlPolicy, String) {
    let mut out = ptr::null_mut();
    let mut msg = [0 as std::ffi::c_char; 128];
    let (sp, sl) = match storage {
        Some(s) => (s.as_mut_ptr(), s.len()),
        None => (ptr::null_mut(), 0),
    };
    let st = unsafe {
        lavl_load(
            blob.as_ptr(),
            blob.len(),
            sp,
            sl,
            mem.as_mut_ptr().cast(),
            mem.len() * 64,
            &mut out,
            msg.as_mut_ptr(),
            msg.len(),
        )
    };
    let text = unsafe { CStr::from_ptr(msg.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    (st, out, text)
}

fn weights(blob: &[u8]) -> Vec<f32> {
    let mut n = 0;
    assert_eq!(
        unsafe { lavl_weights_len(blob.as_ptr(), blob.len(), &mut n) },
        LavlStatus::Ok
    );
    vec![0.0; n]
}

#[test]
fn loads_and_steps_into_caller_memory() {
    let blob = RandomArch::pointmaze_small().blob(1).unwrap();
    let mut storage = weights(&blob);
    let mut mem = handle_mem();
    let (st, p, _) = load(&blob, Some(&mut storage), &mut mem);
    assert_eq!(st, LavlStatus::Ok);
    let mut dims = LavlDims::default();
    assert_eq!(unsafe { lavl_dims(p, &mut dims) }, LavlStatus::Ok);
    assert_eq!(
        (dims.obs_dim, dims.action_dim, dims.has_value),
        (2, 2, true)
    );
    let (obs, goal, mut act) = ([0.1f32, 0.2], [1.0f32, -1.0], [0.0f32; 2]);
    let step = |p, a: &mut [f32]| unsafe {
        lavl_step(
            p,
            obs.as_ptr(),
            2,
            goal.as_ptr(),
            2,
            a.as_mut_ptr(),
            a.len(),
        )
    };
    assert_eq!(step(p, &mut act), LavlStatus::Ok);
    let mut v = 0.0f32;
    assert_eq!(
        unsafe { lavl_value(p, obs.as_ptr(), 2, goal.as_ptr(), 2, &mut v) },
        LavlStatus::Ok
    );
    assert!(v < 0.0);
    assert_eq!(unsafe { lavl_set_replan_every(p, 5) }, LavlStatus::Ok);
    assert_eq!(unsafe { lavl_reset(p) }, LavlStatus::Ok);
    assert_eq!(step(p, &mut act), LavlStatus::Ok);
    let mut long = [7.0f32; 3];
    assert_eq!(step(p, &mut long), LavlStatus::WrongLength);
    assert_eq!(long, [7.0; 3], "output written on error");
}

#[test]
fn rejects_null_arguments() {
    let blob = RandomArch::pointmaze_small().blob(1).unwrap();
    let mut n = 0;
    assert_eq!(
        unsafe { lavl_weights_len(ptr::null(), 10, &mut n) },
        LavlStatus::NullArgument
    );
    assert_eq!(
        unsafe { lavl_weights_len(blob.as_ptr(), blob.len(), ptr::null_mut()) },
        LavlStatus::NullArgument
    );
    let mut a = [0.0f32; 2];
    let st = unsafe {
        lavl_step(
            ptr::null_mut(),
            a.as_ptr(),
            2,
            a.as_ptr(),
            2,
            a.as_mut_ptr(),
            2,
        )
    };
    assert_eq!(st, LavlStatus::NullArgument);
    let mut mem = handle_mem();
    let st = unsafe {
        lavl_load(
            blob.as_ptr(),
            blob.len(),
            ptr::null_mut(),
            0,
            mem.as_mut_ptr().cast(),
            mem.len() * 64,
            ptr::null_mut(),
            ptr::null_mut(),
            0,
        )
    };
    assert_eq!(st, LavlStatus::NullArgument);
}

#[test]
fn rejects_small_handle_memory_and_storage() {
    let blob = RandomArch::pointmaze_small().blob(1).unwrap();
    let mut storage = weights(&blob);
    let mut small = vec![Line([0; 64]); 1];
    let (st, p, msg) = load(&blob, Some(&mut storage), &mut small);
    assert_eq!(st, LavlStatus::BufferTooSmall);
    assert!(p.is_null() && msg.contains("lavl_handle_size"), "{msg}");
    let mut mem = handle_mem();
    let n = storage.len();
    let (st, p, msg) = load(&blob, Some(&mut storage[..n - 1]), &mut mem);
    assert_eq!(st, LavlStatus::BufferTooSmall, "{msg}");
    assert!(p.is_null());
}

#[test]
fn rejects_unaligned_in_place_blob_and_names_bad_blobs() {
    let blob = RandomArch::pointmaze_small().blob(1).unwrap();
    let mut words = vec![0u32; blob.len() / 4 + 2];
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
    bytes[1..1 + blob.len()].copy_from_slice(&blob);
    let mut mem = handle_mem();
    let (st, _, msg) = load(&bytes[1..1 + blob.len()], None, &mut mem);
    assert_eq!(st, LavlStatus::UnalignedBlob, "{msg}");
    bytes[..blob.len()].copy_from_slice(&blob);
    let (st, p, _) = load(&bytes[..blob.len()], None, &mut mem);
    assert_eq!(st, LavlStatus::Ok);
    assert!(!p.is_null());

    let mut storage = weights(&blob);
    let (st, _, msg) = load(&blob[..blob.len() - 1], Some(&mut storage), &mut mem);
    assert_eq!(st, LavlStatus::InvalidBlob);
    assert!(msg.contains("truncated"), "{msg}");
}

#[test]
fn value_without_value_networks_is_missing_network() {
    let arch = RandomArch {
        value: false,
        ..RandomArch::pointmaze_small()
    };
    let blob = arch.blob(3).unwrap();
    let mut storage = weights(&blob);
    let mut mem = handle_mem();
    let (st, p, _) = load(&blob, Some(&mut storage), &mut mem);
    assert_eq!(st, LavlStatus::Ok);
    let (o, mut v) = ([0.0f32; 2], 0.0f32);
    assert_eq!(
        unsafe { lavl_value(p, o.as_ptr(), 2, o.as_ptr(), 2, &mut v) },
        LavlStatus::MissingNetwork
    );
}

#[test]
fn status_names_cover_every_code_and_unknown_ones() {
    for (code, want) in [
        (0, "ok"),
        (3, "invalid model blob"),
        (8, "network absent from the blob"),
        (9, "unknown status"),
        (-1, "unknown status"),
    ] {
        let s = unsafe { CStr::from_ptr(lavl_status_name(code)) };
        assert_eq!(s.to_str().unwrap(), want);
    }
}
