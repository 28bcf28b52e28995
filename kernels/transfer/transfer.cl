// transfer: the device side of the transfer matrix. `fill_pattern` writes the words the host
// compares a download with (the same formula as gpgpu/workloads/transfer pattern_words); `mix_words`
// is the overlap pipeline's kernel, a bijection of uint32 words, exact in every API.

#define PATTERN_MULTIPLIER 2654435761u
#define MIX_MULTIPLIER 747796405u
#define MIX_INCREMENT 2891336453u

__kernel void fill_pattern(__global uint* out, uint count, uint first, uint seed) {
    uint i = get_global_id(0);
    if (i < count) out[i] = ((first + i) * PATTERN_MULTIPLIER) ^ seed;
}

__kernel void mix_words(__global const uint* in, __global uint* out, uint count, uint first) {
    uint i = get_global_id(0);
    if (i < count) out[first + i] = in[first + i] * MIX_MULTIPLIER + MIX_INCREMENT;
}

// what the device itself reads of memory the host wrote (fine-grain SVM's check)
__kernel void copy_words(__global const uint* in, __global uint* out, uint count) {
    uint i = get_global_id(0);
    if (i < count) out[i] = in[i];
}
