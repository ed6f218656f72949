//! A small, seedable, serialisable PRNG (xoshiro256++), so that `--resume` can restore the exact
//! sampling stream from a checkpoint.

/// xoshiro256++ generator with a 256-bit state.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rng {
    state: [u64; 4],
}

fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// Seeds the generator (splitmix64 expansion of the seed, as the xoshiro authors recommend).
    pub fn new(seed: u64) -> Self {
        let mut s = seed;
        let state = [
            splitmix64(&mut s),
            splitmix64(&mut s),
            splitmix64(&mut s),
            splitmix64(&mut s),
        ];
        Rng { state }
    }

    /// Restores a generator from [`Rng::state`].
    pub fn from_state(state: [u64; 4]) -> Self {
        Rng { state }
    }

    /// The full generator state.
    pub fn state(&self) -> [u64; 4] {
        self.state
    }

    /// Next raw 64-bit output.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.state;
        let result = (s[0].wrapping_add(s[3])).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform integer in `[0, n)`; `n` must be positive.
    pub fn below(&mut self, n: usize) -> usize {
        debug_assert!(n > 0);
        // Lemire's multiply-shift; the bias is below 2^-32 for the dataset sizes we use.
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Geometric on `{1, 2, ...}` with success probability `p` (numpy's `geometric`).
    pub fn geometric(&mut self, p: f64) -> usize {
        if p >= 1.0 {
            return 1;
        }
        let u = 1.0 - self.uniform(); // (0, 1]
        let k = (u.ln() / (1.0 - p).ln()).ceil();
        if k < 1.0 {
            1
        } else {
            k.min(usize::MAX as f64 / 2.0) as usize
        }
    }

    /// Uniform in `[-limit, limit)` as f32.
    pub fn symmetric(&mut self, limit: f64) -> f32 {
        ((self.uniform() * 2.0 - 1.0) * limit) as f32
    }
}
