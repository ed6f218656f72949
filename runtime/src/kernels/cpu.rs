//! Run-time CPU detection shared by the x86_64 kernel sets: cpuid and XCR0 read in `core`, as
//! `std::is_x86_feature_detected!` does.

use core::arch::x86_64::{__cpuid, _xgetbv};

/// Whether cpuid has leaf 7 (the extended features both kernel sets need) and the OS saves
/// every register state in `xcr0_mask` (XCR0 bits: 0b110 for SSE + AVX, 0b1110_0110 with the
/// AVX-512 opmask and `zmm` states); `leaf1_ecx` bits must also be set (e.g. FMA).
pub(crate) fn os_saves(xcr0_mask: u64, leaf1_ecx: u32) -> bool {
    if __cpuid(0).eax < 7 {
        return false;
    }
    let ecx = __cpuid(1).ecx;
    // OSXSAVE (bit 27): the CPU has XGETBV and the OS has enabled XSAVE.
    if ecx & (1 << 27) == 0 || ecx & leaf1_ecx != leaf1_ecx {
        return false;
    }
    #[allow(unsafe_code)]
    // SAFETY: OSXSAVE, checked above, says the CPU has XSAVE/XGETBV and the OS has enabled it.
    let xcr0 = unsafe { _xgetbv(0) };
    xcr0 & xcr0_mask == xcr0_mask
}
