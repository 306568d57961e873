/* glibc_versions.h: the base symbol version of every C library function a native FMU may
 * call, forced into each file of a GNU/Linux binary (-include, fmukit/platforms.py; not part
 * of an FMU's sources/).
 *
 * Two reasons.  A reference bound to the oldest version (GLIBC_2.2.5 on x86-64, GLIBC_2.17 on
 * aarch64) loads on every glibc since that version.  And the reference is satisfied by the C
 * library only: zig links its compiler runtime as one object (it holds the CPU-feature probe
 * of the kernels' target clones) and that object also defines sin, cos, log, sqrt, ceil,
 * memcpy and memset, which would otherwise take precedence over glibc's and give other bits. */
#ifndef FMUKIT_GLIBC_VERSIONS_H
#define FMUKIT_GLIBC_VERSIONS_H

#if defined(__x86_64__)
#define FMUKIT_GLIBC_BASE "GLIBC_2.2.5"
#elif defined(__aarch64__)
#define FMUKIT_GLIBC_BASE "GLIBC_2.17"
#endif

#ifdef FMUKIT_GLIBC_BASE
#define FMUKIT_PIN(name) __asm__(".symver " #name "," #name "@" FMUKIT_GLIBC_BASE);
/* libm (C99 double functions) */
FMUKIT_PIN(acos) FMUKIT_PIN(asin) FMUKIT_PIN(atan) FMUKIT_PIN(atan2) FMUKIT_PIN(cos)
FMUKIT_PIN(sin) FMUKIT_PIN(tan) FMUKIT_PIN(sincos) FMUKIT_PIN(cosh) FMUKIT_PIN(sinh)
FMUKIT_PIN(tanh) FMUKIT_PIN(acosh) FMUKIT_PIN(asinh) FMUKIT_PIN(atanh) FMUKIT_PIN(exp)
FMUKIT_PIN(exp2) FMUKIT_PIN(expm1) FMUKIT_PIN(log) FMUKIT_PIN(log2) FMUKIT_PIN(log10)
FMUKIT_PIN(log1p) FMUKIT_PIN(pow) FMUKIT_PIN(sqrt) FMUKIT_PIN(cbrt) FMUKIT_PIN(hypot)
FMUKIT_PIN(fabs) FMUKIT_PIN(ceil) FMUKIT_PIN(floor) FMUKIT_PIN(trunc) FMUKIT_PIN(round)
FMUKIT_PIN(lround) FMUKIT_PIN(nearbyint) FMUKIT_PIN(rint) FMUKIT_PIN(fmod)
FMUKIT_PIN(remainder) FMUKIT_PIN(fma) FMUKIT_PIN(fmin) FMUKIT_PIN(fmax) FMUKIT_PIN(fdim)
FMUKIT_PIN(frexp) FMUKIT_PIN(ldexp) FMUKIT_PIN(modf) FMUKIT_PIN(copysign)
/* libc functions the compiler runtime also defines */
FMUKIT_PIN(memcpy) FMUKIT_PIN(memmove) FMUKIT_PIN(memset) FMUKIT_PIN(memcmp)
FMUKIT_PIN(strlen)
#undef FMUKIT_PIN
#endif

#endif
