// The handshake mailboxes of the bottom-up builds (build/apetrei.cl, build/hlbvh_finish.cl).
#ifndef CLBVH_BUILD_HANDSHAKE_H
#define CLBVH_BUILD_HANDSHAKE_H

// Handshake mailboxes of the bottom-up builds (apetrei_build, hlbvh_finish): at each node the
// first of its two children to arrive leaves its box and figures there and stops, the second
// takes them and goes on (Apetrei 2014, section 3). Every child puts its words (mail_put), then
// mail_publish, then the exchange on the parent's flag; the second arrival calls mail_acquire,
// takes its sibling's words (mail_take) and empties its own box (mail_clear) and the flag
// (flag_reset), so that every word holds CLBVH_INVALID (the empty mark) again when the kernel
// ends.
//
// By default the words travel through atomics, each on its own. OpenCL 1.2 promises nothing
// about when a plain store of one work-group becomes visible to another within a kernel, and
// its atomics are relaxed: the flag exchange orders nothing around it. So the put is an
// atomic_xchg and so is the take, which leaves the empty mark behind. A word may still be on
// its way when the flag says the sibling came first (nothing orders two atomics to different
// addresses), so a take that finds the empty mark retries; the put it waits for was issued
// before the sibling's flag exchange, so it needs no further step of the sibling's to arrive.
// No value put is CLBVH_INVALID: boxes and costs are finite floats (all ones is a NaN), counts
// stay below 2^32 - 1. No mem_fence: Mesa 22.3's Rusticl turns mem_fence into a work-group
// barrier (tests/repro/rusticl_mem_fence_loop.cl), which in a loop whose trip count differs
// between work-items stops them early.
//
// CLBVH_FENCED_HANDSHAKE (the host sets it for CPU-shaped kernels on PoCL, where the atomic
// words cost most: each locked instruction waits for the stores before it): plain stores, a
// mem_fence before the exchange and after it, volatile loads, and no emptying. That relies on what
// OpenCL 1.2 leaves open, a coherent memory and fences that order plain accesses for other
// work-groups too, which holds on x86 under PoCL (the fence stops the compiler, x86 keeps stores in
// order).
#if CLBVH_FENCED_HANDSHAKE
#define mail_publish() mem_fence(CLK_GLOBAL_MEM_FENCE)
#define mail_acquire() mem_fence(CLK_GLOBAL_MEM_FENCE)

CLBVH_INLINE void mail_put(__global uint* box, uint word, uint value) { box[word] = value; }

CLBVH_INLINE void flag_reset(__global uint* flag) { *flag = CLBVH_INVALID; }

CLBVH_INLINE uint mail_take(__global uint* box, uint word) {
  return ((volatile __global uint*)box)[word];
}

// Nothing to empty: the fenced form never looks for the empty mark, and the host compiles
// every program of a context in one form.
CLBVH_INLINE void mail_clear(__global uint* box, uint words) {}
#else
#define mail_publish()
#define mail_acquire()

CLBVH_INLINE void mail_put(__global uint* box, uint word, uint value) {
  atomic_xchg(&box[word], value);
}

// A plain store to a word that another work-item exchanged in this kernel is a data race in
// OpenCL 1.2 (whose atomics order nothing), so the flag is emptied by an exchange too.
CLBVH_INLINE void flag_reset(__global uint* flag) { atomic_xchg(flag, CLBVH_INVALID); }

CLBVH_INLINE uint mail_take(__global uint* box, uint word) {
  uint value = atomic_xchg(&box[word], CLBVH_INVALID);
  while (value == CLBVH_INVALID) value = atomic_xchg(&box[word], CLBVH_INVALID);
  return value;
}

// Empties the second arrival's own box, which the sibling never takes: plain stores, read only
// by the next build's kernel.
CLBVH_INLINE void mail_clear(__global uint* box, uint words) {
  for (uint i = 0; i < words; ++i) box[i] = CLBVH_INVALID;
}
#endif

#endif  // CLBVH_BUILD_HANDSHAKE_H
