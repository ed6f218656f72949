//! Run-time CPU detection shared by the x86_64 kernel sets: cpuid and XCR0 read in `core`, as
//! `std::is_x86_feature_detected!` does, and the CPU's vendor, family and model (for choices
//! that depend on the core's design, not its features).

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

/// The CPU family and model (each base plus extended, as AMD numbers them) of an AMD CPU,
/// `None` for other vendors.
pub(crate) fn amd_family_model() -> Option<(u32, u32)> {
    let vendor = __cpuid(0);
    // "AuthenticAMD" in ebx, edx, ecx.
    let amd = (vendor.ebx, vendor.edx, vendor.ecx) == (0x6874_7541, 0x6974_6e65, 0x444d_4163);
    amd.then(|| family_model(__cpuid(1).eax))
}

/// Family and model from cpuid leaf 1's eax: the extended fields count only when the base
/// family is 0Fh (AMD's CPUID specification), as on every Zen.
fn family_model(eax: u32) -> (u32, u32) {
    let base = (eax >> 8) & 0xf;
    let model = (eax >> 4) & 0xf;
    if base == 0xf {
        (base + ((eax >> 20) & 0xff), model | ((eax >> 12) & 0xf0))
    } else {
        (base, model)
    }
}

#[cfg(test)]
mod tests {
    use super::family_model;

    #[test]
    fn family_and_model_decode_the_extended_fields() {
        // Leaf 1 eax of the EPYCs this project has been timed on (family, model, stepping).
        assert_eq!(family_model(0x0083_0F10), (0x17, 0x31)); // Zen 2, Rome
        assert_eq!(family_model(0x00A0_0F11), (0x19, 0x01)); // Zen 3, Milan
        assert_eq!(family_model(0x00A1_0F11), (0x19, 0x11)); // Zen 4, Genoa
        // Below family 0Fh the extended fields are ignored.
        assert_eq!(family_model(0x00FF_0635), (0x6, 0x3));
    }
}
