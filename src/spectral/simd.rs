//! Run-time dispatch of the hand-written kernels (interleaved triangular solves, Gram
//! products) to AVX2 + FMA code when the CPU has it.
//!
//! The crate is built for the baseline x86-64 target (SSE2), so without dispatch these loops
//! are compiled to 2-wide vectors and separate multiplies and adds. [`dispatch`] runs a
//! [`Kernel`] inside pulp's `V3` (AVX2 + FMA) context: every `#[inline(always)]` function it calls
//! is compiled with those features, and [`madd`] with `FMA = true` becomes one fused
//! multiply-add. On other CPUs (and architectures) the kernel runs as is with `FMA = false`
//! (plain multiply and add: `f64::mul_add` without hardware FMA is a slow library call).

/// Runs `f::<true>` with AVX2 + FMA enabled when the CPU supports them, `f::<false>` otherwise.
#[inline(always)]
pub(crate) fn dispatch<R>(f: impl Kernel<Output = R>) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if let Some(simd) = pulp::x86::V3::try_new() {
            return pulp::Simd::vectorize(simd, Fused(f));
        }
    }
    f.run::<false>()
}

/// A kernel generic over the use of fused multiply-adds (see [`madd`]).
pub(crate) trait Kernel {
    /// Result of the kernel.
    type Output;
    /// Runs the kernel; `FMA` selects [`madd`]'s form.
    fn run<const FMA: bool>(self) -> Self::Output;
}

#[cfg(target_arch = "x86_64")]
struct Fused<K>(K);

#[cfg(target_arch = "x86_64")]
impl<K: Kernel> pulp::WithSimd for Fused<K> {
    type Output = K::Output;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        self.0.run::<true>()
    }
}

/// `a · b + c`, fused when `FMA`.
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}
