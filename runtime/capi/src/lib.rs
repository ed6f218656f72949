//! C ABI of `lavl-runtime` (header: `include/lavl.h`, example: `examples/controller.c`).
//!
//! The caller owns every byte: the blob, the weight storage (optional: without it the blob is
//! read in place) and the memory of the handle itself (`lavl_handle_size()` bytes aligned to
//! `lavl_handle_align()`). Nothing here allocates, and no call panics on any input; every call
//! returns a [`LavlStatus`].
//!
//! # Safety contract (C side)
//! Pointers are either NULL (reported as `LAVL_STATUS_NULL_ARGUMENT`) or valid for the lengths
//! passed with them; the blob, the storage and the handle memory stay alive and do not move
//! while the handle is used; one handle is used by one thread at a time.

use core::ffi::c_char;
use core::mem::{MaybeUninit, align_of, size_of};
use core::ptr;
use core::slice;

use lavl_runtime::{LoadError, Model, Policy, PolicyKind, StepError};

/// Result of every call.
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LavlStatus {
    /// Success.
    Ok = 0,
    /// A required pointer was NULL.
    NullArgument = 1,
    /// The handle memory or the weight storage is smaller than needed (or misaligned).
    BufferTooSmall = 2,
    /// The blob was rejected; the message buffer of `lavl_load` says why.
    InvalidBlob = 3,
    /// The blob is read in place but is not 4-byte aligned: pass storage or align it.
    UnalignedBlob = 4,
    /// An input or output array has the wrong length for this model.
    WrongLength = 5,
    /// An observation or goal holds NaN or infinity; the outputs were not written.
    NonFiniteInput = 6,
    /// A network produced NaN or infinity (inputs of extreme magnitude); outputs not written.
    NonFiniteOutput = 7,
    /// The blob lacks a network this call needs (e.g. value networks for `lavl_value`).
    MissingNetwork = 8,
}

/// A model's dimensions, as `lavl_dims` reports them.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LavlDims {
    /// Observation length.
    pub obs_dim: usize,
    /// Goal length.
    pub goal_dim: usize,
    /// Action length.
    pub action_dim: usize,
    /// Subgoal length (0 for a flat policy).
    pub subgoal_dim: usize,
    /// Subgoal steps k the model was trained with.
    pub subgoal_steps: u32,
    /// Whether `lavl_value` / `lavl_encode_goal` are available.
    pub has_value: bool,
    /// Hierarchical (true) or flat (false) policy.
    pub hierarchical: bool,
}

/// Opaque policy handle; lives in caller memory of `lavl_handle_size()` bytes.
pub struct LavlPolicy {
    _private: [u8; 0],
}

/// What the handle memory holds. `policy` borrows `model` in the same memory, which is why the
/// handle must not move after `lavl_load`.
struct Handle {
    model: Model<'static>,
    policy: MaybeUninit<Policy<'static, 'static>>,
}

impl Handle {
    /// # Safety
    /// `h` comes from a successful `lavl_load`.
    unsafe fn policy<'h>(h: *mut LavlPolicy) -> Option<&'h mut Policy<'static, 'static>> {
        // SAFETY: lavl_load initialised a Handle at this address (caller contract).
        unsafe {
            (h as *mut Handle)
                .as_mut()
                .map(|h| h.policy.assume_init_mut())
        }
    }
}

fn step_status(e: StepError) -> LavlStatus {
    match e {
        StepError::WrongLength { .. } => LavlStatus::WrongLength,
        StepError::NonFinite { .. } => LavlStatus::NonFiniteInput,
        StepError::NonFiniteOutput { .. } => LavlStatus::NonFiniteOutput,
        StepError::MissingNetwork { .. } => LavlStatus::MissingNetwork,
    }
}

fn status(r: Result<(), StepError>) -> LavlStatus {
    r.map_or_else(step_status, |()| LavlStatus::Ok)
}

/// Writes `Display` of `e` into a C buffer, truncated and NUL-terminated.
fn write_message(buf: *mut c_char, len: usize, e: &dyn core::fmt::Display) {
    if buf.is_null() || len == 0 {
        return;
    }
    struct Sink<'b> {
        out: &'b mut [u8],
        at: usize,
    }
    impl core::fmt::Write for Sink<'_> {
        fn write_str(&mut self, s: &str) -> core::fmt::Result {
            let room = self.out.len().saturating_sub(1 + self.at);
            let n = s.len().min(room);
            self.out[self.at..self.at + n].copy_from_slice(&s.as_bytes()[..n]);
            self.at += n;
            Ok(())
        }
    }
    // SAFETY: caller contract: buf is valid for len bytes.
    let out = unsafe { slice::from_raw_parts_mut(buf as *mut u8, len) };
    let mut sink = Sink { out, at: 0 };
    let _ = core::fmt::write(&mut sink, format_args!("{e}"));
    let at = sink.at;
    sink.out[at] = 0;
}

/// # Safety
/// `p` is NULL or valid for `len` elements.
unsafe fn input<'s, T>(p: *const T, len: usize) -> Option<&'s [T]> {
    // SAFETY: caller contract.
    (!p.is_null()).then(|| unsafe { slice::from_raw_parts(p, len) })
}

/// # Safety
/// `p` is NULL or valid for writes of `len` elements.
unsafe fn output<'s, T>(p: *mut T, len: usize) -> Option<&'s mut [T]> {
    // SAFETY: caller contract.
    (!p.is_null()).then(|| unsafe { slice::from_raw_parts_mut(p, len) })
}

/// Bytes of caller memory a handle needs.
#[unsafe(no_mangle)]
pub extern "C" fn lavl_handle_size() -> usize {
    size_of::<Handle>()
}

/// Alignment the handle memory needs.
#[unsafe(no_mangle)]
pub extern "C" fn lavl_handle_align() -> usize {
    align_of::<Handle>()
}

/// Number of floats of weight storage `lavl_load` needs for this blob (written to `*out_len`).
///
/// # Safety
/// `blob` is valid for `blob_len` bytes; `out_len` is valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_weights_len(
    blob: *const u8,
    blob_len: usize,
    out_len: *mut usize,
) -> LavlStatus {
    // SAFETY: caller contract.
    let (Some(bytes), Some(out)) = (unsafe { input(blob, blob_len) }, unsafe {
        out_len.as_mut()
    }) else {
        return LavlStatus::NullArgument;
    };
    match Model::weights_len(bytes) {
        Ok(n) => {
            *out = n;
            LavlStatus::Ok
        }
        Err(_) => LavlStatus::InvalidBlob,
    }
}

/// Validates `blob` and builds a policy handle in `handle_mem`.
///
/// With `storage` non-NULL the weights are copied into it (`storage_len` floats, at least
/// `lavl_weights_len`; on AVX-512 CPUs some bf16 matrices in the kernel's reading order); the
/// blob may then be freed. With `storage` NULL the blob is read in
/// place: it must be 4-byte aligned and outlive the handle. On failure `*out` is left NULL and,
/// when `message` is non-NULL, a NUL-terminated reason (field, expected, found) is written to it.
///
/// # Safety
/// See the crate's safety contract.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_load(
    blob: *const u8,
    blob_len: usize,
    storage: *mut f32,
    storage_len: usize,
    handle_mem: *mut core::ffi::c_void,
    handle_mem_len: usize,
    out: *mut *mut LavlPolicy,
    message: *mut c_char,
    message_len: usize,
) -> LavlStatus {
    if out.is_null() || handle_mem.is_null() {
        return LavlStatus::NullArgument;
    }
    // SAFETY: out is non-null and writable (caller contract).
    unsafe { *out = ptr::null_mut() };
    // SAFETY: caller contract; the blob outlives the handle when read in place.
    let bytes: &'static [u8] = match unsafe { input(blob, blob_len) } {
        Some(b) => b,
        None => return LavlStatus::NullArgument,
    };
    if handle_mem_len < size_of::<Handle>()
        || !(handle_mem as usize).is_multiple_of(align_of::<Handle>())
    {
        write_message(
            message,
            message_len,
            &"handle memory smaller than lavl_handle_size() or not aligned to lavl_handle_align()",
        );
        return LavlStatus::BufferTooSmall;
    }
    let loaded = if storage.is_null() {
        Model::from_bytes(bytes)
    } else {
        // SAFETY: caller contract: storage valid for storage_len floats, outlives the handle.
        let storage: &'static mut [f32] =
            unsafe { slice::from_raw_parts_mut(storage, storage_len) };
        Model::load_into(bytes, storage)
    };
    let model = match loaded {
        Ok(m) => m,
        Err(e) => {
            write_message(message, message_len, &e);
            return match e {
                LoadError::UnalignedBuffer { .. } => LavlStatus::UnalignedBlob,
                LoadError::StorageTooSmall { .. } => LavlStatus::BufferTooSmall,
                _ => LavlStatus::InvalidBlob,
            };
        }
    };
    let handle = handle_mem as *mut Handle;
    // SAFETY: handle_mem is large and aligned enough (checked above) and exclusively ours.
    unsafe {
        ptr::write(
            handle,
            Handle {
                model,
                policy: MaybeUninit::uninit(),
            },
        );
        let model: &'static Model<'static> = &(*handle).model;
        (*handle).policy.write(Policy::new(model));
        *out = handle as *mut LavlPolicy;
    }
    LavlStatus::Ok
}

/// Writes the model's dimensions to `*dims`.
///
/// # Safety
/// `policy` comes from `lavl_load`; `dims` is valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_dims(policy: *const LavlPolicy, dims: *mut LavlDims) -> LavlStatus {
    // SAFETY: caller contract.
    let (Some(p), Some(d)) = (unsafe { Handle::policy(policy as *mut _) }, unsafe {
        dims.as_mut()
    }) else {
        return LavlStatus::NullArgument;
    };
    let m = p.model().meta();
    *d = LavlDims {
        obs_dim: m.obs_dim,
        goal_dim: m.goal_dim,
        action_dim: m.action_dim,
        subgoal_dim: m.subgoal_dim,
        subgoal_steps: m.subgoal_steps,
        has_value: m.has_value,
        hierarchical: m.kind == PolicyKind::Hierarchical,
    };
    LavlStatus::Ok
}

/// Re-plan the subgoal every `k` steps (1, the default, is the reference behaviour); resets.
///
/// # Safety
/// `policy` comes from `lavl_load`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_set_replan_every(policy: *mut LavlPolicy, k: u32) -> LavlStatus {
    // SAFETY: caller contract.
    let Some(p) = (unsafe { Handle::policy(policy) }) else {
        return LavlStatus::NullArgument;
    };
    // Rebuilt in place: this also forgets the current subgoal.
    let model = p.model();
    *p = Policy::new(model).with_replan_every(k);
    LavlStatus::Ok
}

/// Forgets the current subgoal (call at episode start).
///
/// # Safety
/// `policy` comes from `lavl_load`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_reset(policy: *mut LavlPolicy) -> LavlStatus {
    // SAFETY: caller contract.
    match unsafe { Handle::policy(policy) } {
        Some(p) => {
            p.reset();
            LavlStatus::Ok
        }
        None => LavlStatus::NullArgument,
    }
}

/// One control step: subgoal (re-planned per `lavl_set_replan_every`) then action, clipped to
/// the blob's bounds, into `action` (`action_len` = action_dim). On any error `action` is
/// untouched, so NaN never reaches the actuators.
///
/// # Safety
/// `policy` comes from `lavl_load`; arrays are valid for their lengths.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_step(
    policy: *mut LavlPolicy,
    obs: *const f32,
    obs_len: usize,
    goal: *const f32,
    goal_len: usize,
    action: *mut f32,
    action_len: usize,
) -> LavlStatus {
    // SAFETY: caller contract.
    let (Some(p), Some(o), Some(g), Some(a)) = (unsafe {
        (
            Handle::policy(policy),
            input(obs, obs_len),
            input(goal, goal_len),
            output(action, action_len),
        )
    }) else {
        return LavlStatus::NullArgument;
    };
    status(p.step(o, g, a))
}

/// High-level policy mean for `(obs, goal)`, length-normalised, into `subgoal`.
///
/// # Safety
/// As `lavl_step`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_subgoal(
    policy: *mut LavlPolicy,
    obs: *const f32,
    obs_len: usize,
    goal: *const f32,
    goal_len: usize,
    subgoal: *mut f32,
    subgoal_len: usize,
) -> LavlStatus {
    // SAFETY: caller contract.
    let (Some(p), Some(o), Some(g), Some(s)) = (unsafe {
        (
            Handle::policy(policy),
            input(obs, obs_len),
            input(goal, goal_len),
            output(subgoal, subgoal_len),
        )
    }) else {
        return LavlStatus::NullArgument;
    };
    status(p.subgoal(o, g, s))
}

/// Low-level policy mean for `(obs, subgoal)`, clipped, into `action`.
///
/// # Safety
/// As `lavl_step`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_action(
    policy: *mut LavlPolicy,
    obs: *const f32,
    obs_len: usize,
    subgoal: *const f32,
    subgoal_len: usize,
    action: *mut f32,
    action_len: usize,
) -> LavlStatus {
    // SAFETY: caller contract.
    let (Some(p), Some(o), Some(s), Some(a)) = (unsafe {
        (
            Handle::policy(policy),
            input(obs, obs_len),
            input(subgoal, subgoal_len),
            output(action, action_len),
        )
    }) else {
        return LavlStatus::NullArgument;
    };
    status(p.action(o, s, a))
}

/// The LAN value -||phi_S(obs) - phi_G(phi(goal))|| into `*value` (a steps-to-goal estimate).
/// `LAVL_STATUS_MISSING_NETWORK` when the blob was exported without value networks.
///
/// # Safety
/// As `lavl_step`; `value` is valid for a write.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_value(
    policy: *mut LavlPolicy,
    obs: *const f32,
    obs_len: usize,
    goal: *const f32,
    goal_len: usize,
    value: *mut f32,
) -> LavlStatus {
    // SAFETY: caller contract.
    let (Some(p), Some(o), Some(g), Some(v)) = (unsafe {
        (
            Handle::policy(policy),
            input(obs, obs_len),
            input(goal, goal_len),
            value.as_mut(),
        )
    }) else {
        return LavlStatus::NullArgument;
    };
    match p.value(o, g) {
        Ok(x) => {
            *v = x;
            LavlStatus::Ok
        }
        Err(e) => step_status(e),
    }
}

/// phi(goal), length-normalised, into `phi` (`subgoal_dim` long).
///
/// # Safety
/// As `lavl_step`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lavl_encode_goal(
    policy: *mut LavlPolicy,
    goal: *const f32,
    goal_len: usize,
    phi: *mut f32,
    phi_len: usize,
) -> LavlStatus {
    // SAFETY: caller contract.
    let (Some(p), Some(g), Some(out)) = (unsafe {
        (
            Handle::policy(policy),
            input(goal, goal_len),
            output(phi, phi_len),
        )
    }) else {
        return LavlStatus::NullArgument;
    };
    status(p.encode_goal(g, out))
}

/// A static, NUL-terminated name for a status (for logs).
#[unsafe(no_mangle)]
/// Takes the plain integer so that any value a C caller passes is defined behaviour.
pub extern "C" fn lavl_status_name(status: i32) -> *const c_char {
    const NAMES: [&[u8]; 9] = [
        b"ok\0",
        b"null argument\0",
        b"buffer too small or misaligned\0",
        b"invalid model blob\0",
        b"blob not 4-byte aligned for in-place reading\0",
        b"array length does not match the model\0",
        b"non-finite observation or goal\0",
        b"network output not finite\0",
        b"network absent from the blob\0",
    ];
    let s: &'static [u8] = usize::try_from(status)
        .ok()
        .and_then(|i| NAMES.get(i).copied())
        .unwrap_or(b"unknown status\0");
    s.as_ptr() as *const c_char
}
