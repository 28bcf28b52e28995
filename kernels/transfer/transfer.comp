#version 430
// transfer: fill_pattern (KERNEL_FILL) and the overlap pipeline's mix (KERNEL_MIX), as
// transfer.cl. The grid is folded into 2-D (GLSLDevice.grid): the flat group index is rebuilt
// from gl_WorkGroupID and the group count uniform.
layout(local_size_x = 256) in;

layout(std430, binding = 0) buffer Out { uint words_out[]; };
layout(std430, binding = 1) readonly buffer In { uint words_in[]; };

uniform uint count;
uniform uint first;
uniform uint seed;
uniform uint group_count;

const uint PATTERN_MULTIPLIER = 2654435761u;
const uint MIX_MULTIPLIER = 747796405u;
const uint MIX_INCREMENT = 2891336453u;

void main() {
    uint group = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
    uint i = group * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (group >= group_count || i >= count) return;
#ifdef KERNEL_FILL
    words_out[i] = ((first + i) * PATTERN_MULTIPLIER) ^ seed;
#endif
#ifdef KERNEL_MIX
    words_out[first + i] = words_in[first + i] * MIX_MULTIPLIER + MIX_INCREMENT;
#endif
}
