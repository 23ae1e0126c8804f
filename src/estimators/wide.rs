//! The estimators' hot loops compiled a second time with AVX2, taken when the CPU has it.
//!
//! [`run`] calls its closure from a function compiled for AVX2. The closure must be marked
//! `#[inline(always)]` (the compiler left a large one as a call, compiled for the baseline),
//! and so must what it calls to be compiled for AVX2 with it: the RTS
//! step's rows of 15 values then go four at a time instead of two (a third fewer instructions
//! a step). Only the instructions differ: Rust neither reassociates nor fuses floating-point
//! operations, so both variants make the same bits (the smoother's unit test compares them;
//! the one-day product's md5 is unchanged). Elsewhere, or on a CPU without AVX2, the closure
//! runs as compiled for the target's baseline.

/// `f()`, compiled with AVX2 where the CPU has it; `f` is an `#[inline(always)]` closure (see
/// the module's comment).
#[allow(unsafe_code)]
#[inline(always)]
pub fn run<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(test)]
    if BASELINE.get() {
        return f();
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the one requirement of a `target_feature` function is that the CPU has the
        // feature, checked just above.
        return unsafe { avx2(f) };
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// Whether [`run`] takes the AVX2 variant on this CPU.
pub fn enabled() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

#[cfg(test)]
thread_local! {
    static BASELINE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// `f()` with every [`run`] inside it on the baseline variant, for the tests that compare the
/// two.
#[cfg(test)]
pub fn baseline<R>(f: impl FnOnce() -> R) -> R {
    BASELINE.set(true);
    let r = f();
    BASELINE.set(false);
    r
}
