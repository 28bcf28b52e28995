#version 430
// Separable Gaussian blur, clamp-to-edge: the GLSL twin of blur.cl (same taps, same order, same
// clamping). Injected after #version:
//   RADIUS, GROUP_X, GROUP_Y, WEIGHTS_MODE (0 a std140 uniform block, 1 a std430 storage buffer,
//   2 compile-time WEIGHT_LIST), WEIGHT_LIST (mode 2 only);
//   CHANNELS (1: a pixel is a float, 4: a vec4 RGBA), ITEMS (consecutive output pixels along x
//   per invocation), SRC_FORMAT and DST_FORMAT (FORMAT_* below), OUT_SCALE (255 where the values
//   arrive normalised from an RGBA8 texture and leave as rgba8; else 1);
//   exactly one entry: KERNEL_DIRECT, KERNEL_ROWS, KERNEL_COLUMNS, KERNEL_ROWS_LOCAL,
//   KERNEL_COLUMNS_LOCAL, KERNEL_FUSED_LOCAL, KERNEL_SLIDING_PRIVATE (with STRIP_ROWS),
//   KERNEL_ROWS_IMAGE, KERNEL_COLUMNS_IMAGE, KERNEL_ROWS_LINEAR or KERNEL_COLUMNS_LINEAR (the
//   last two with MERGED, WEIGHT_COUNT).
// Uniforms: width, height. Images are row-major, one element per pixel.
// Bindings: storage 0 src, 1 dst, 2 weights (mode 1); uniform block 0 weights (mode 0);
// texture unit 0 the sampled source; image unit 0 the row pass's output (texture entries).
// Indices are clamped, never read out of range; the dispatch covers the image with work-groups
// of GROUP_X x GROUP_Y invocations, each GROUP_X * ITEMS pixels wide (and, sliding-private,
// GROUP_Y * STRIP_ROWS rows high); edge invocations idle.

#define FORMAT_FLOAT 0    // storage buffer of float (CHANNELS 1) or vec4 (CHANNELS 4), std430
#define FORMAT_RGBA8 1    // storage buffer of one uint per pixel: R in the low byte, 0..255
#define FORMAT_TEXTURE 2  // source: sampler2D (texelFetch / texture); destination: image2D

#define TAPS (2 * RADIUS + 1)
#define WINDOW (TAPS + ITEMS - 1)  // the taps ITEMS neighbouring row outputs read together
#ifndef WEIGHT_COUNT
#define WEIGHT_COUNT TAPS  // linear-sampling passes 2 x MERGED floats: (offset, weight) pairs
#endif
#ifndef OUT_SCALE
#define OUT_SCALE 1.0
#endif

layout(local_size_x = GROUP_X, local_size_y = GROUP_Y) in;

uniform int width;
uniform int height;

#if WEIGHTS_MODE == 0
// std140 pads every float array element to 16 bytes: pack four weights per vec4 instead.
layout(std140, binding = 0) uniform Weights { vec4 weights_v[(WEIGHT_COUNT + 3) / 4]; };
#define WEIGHT(k) weights_v[(k) / 4][(k) % 4]
#elif WEIGHTS_MODE == 1
layout(std430, binding = 2) readonly buffer Weights { float weights[]; };
#define WEIGHT(k) weights[(k)]
#else
const float compiled_weights[WEIGHT_COUNT] = float[](WEIGHT_LIST);
#define WEIGHT(k) compiled_weights[(k)]
#endif

// ---- pixels: every sum runs in float / vec4; only an rgba8 store rounds --------------------
#if CHANNELS == 1
#define PIXEL float
#define TEXEL(t) (t).r
#define MID_LAYOUT r32f
#define AS_TEXEL(v) vec4((v), 0.0, 0.0, 1.0)
#else
#define PIXEL vec4
#define TEXEL(t) (t)
#define MID_LAYOUT rgba32f
#define AS_TEXEL(v) (v)
#endif

// The bytes as 0..255 exactly (unpackUnorm4x8 * 255 can miss an integer by an ulp).
vec4 unpack_rgba8(uint p) { return vec4(uvec4(p, p >> 8, p >> 16, p >> 24) & 0xFFu); }

// Saturate, then round half to even: the result equals numpy's np.round of the float value
// (and OpenCL's convert_uchar4_sat_rte), on every driver.
uint pack_rgba8(vec4 v) {
    const uvec4 b = uvec4(roundEven(clamp(v, 0.0, 255.0)));
    return b.x | (b.y << 8) | (b.z << 16) | (b.w << 24);
}

#if SRC_FORMAT == FORMAT_TEXTURE
layout(binding = 0) uniform sampler2D src_tex;
#define FETCH(x, y) TEXEL(texelFetch(src_tex, ivec2((x), (y)), 0))
#elif SRC_FORMAT == FORMAT_RGBA8
layout(std430, binding = 0) readonly buffer Src { uint src[]; };
#define LOAD(x, y) unpack_rgba8(src[(y) * width + (x)])
#else
layout(std430, binding = 0) readonly buffer Src { PIXEL src[]; };
#define LOAD(x, y) src[(y) * width + (x)]
#endif

#if DST_FORMAT == FORMAT_TEXTURE
layout(MID_LAYOUT, binding = 0) writeonly uniform image2D mid_img;
#define STORE(x, y, v) imageStore(mid_img, ivec2((x), (y)), AS_TEXEL(v))
#elif DST_FORMAT == FORMAT_RGBA8
layout(std430, binding = 1) writeonly buffer Dst { uint dst[]; };
#define STORE(x, y, v) dst[(y) * width + (x)] = pack_rgba8((v) * OUT_SCALE)
#else
layout(std430, binding = 1) writeonly buffer Dst { PIXEL dst[]; };
#define STORE(x, y, v) dst[(y) * width + (x)] = (v)
#endif

int clamp_index(int i, int n) { return clamp(i, 0, n - 1); }

// ---- register reuse along a row: one load of WINDOW taps serves ITEMS outputs ------------
PIXEL win[WINDOW];  // per invocation (a private global); loops of constant trip count unroll

// Output k of the window: taps i = 0..TAPS-1 in blur.cl's order.
PIXEL window_sum(int k) {
    PIXEL total = PIXEL(0.0);
    for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * win[k + i];
    return total;
}

// The window's ITEMS outputs from pixel x0 on, those past the right edge dropped.
void store_window(int x0, int y) {
    for (int k = 0; k < ITEMS; ++k)
        if (x0 + k < width) STORE(x0 + k, y, window_sum(k));
}

// This invocation's first output pixel along x, and its row.
int first_x() { return int(gl_GlobalInvocationID.x) * ITEMS; }
int row_y() { return int(gl_GlobalInvocationID.y); }

#if defined(KERNEL_DIRECT)
// direct-2d: every output reads (2r+1)^2 taps of the input, weights as an outer product.
void main() {
    const int x0 = first_x(), y = row_y();
    if (x0 >= width || y >= height) return;
    PIXEL total[ITEMS];
    for (int k = 0; k < ITEMS; ++k) total[k] = PIXEL(0.0);
    for (int j = 0; j < TAPS; ++j) {
        const int yy = clamp_index(y + j - RADIUS, height);
        for (int i = 0; i < WINDOW; ++i) win[i] = LOAD(clamp_index(x0 + i - RADIUS, width), yy);
        for (int k = 0; k < ITEMS; ++k) total[k] += WEIGHT(j) * window_sum(k);
    }
    for (int k = 0; k < ITEMS; ++k)
        if (x0 + k < width) STORE(x0 + k, y, total[k]);
}

#elif defined(KERNEL_ROWS)
// separable-global: row pass, then (another dispatch) the column pass, straight from buffers.
void main() {
    const int x0 = first_x(), y = row_y();
    if (x0 >= width || y >= height) return;
    if (x0 >= RADIUS && x0 + ITEMS - 1 + RADIUS < width) {  // interior: unclamped, as blur.cl
        for (int i = 0; i < WINDOW; ++i) win[i] = LOAD(x0 + i - RADIUS, y);
    } else {
        for (int i = 0; i < WINDOW; ++i) win[i] = LOAD(clamp_index(x0 + i - RADIUS, width), y);
    }
    store_window(x0, y);
}

#elif defined(KERNEL_COLUMNS)
// Row by row, ITEMS neighbouring columns at a time (contiguous loads); loads past the right
// edge are clamped, their outputs dropped.
void main() {
    const int x0 = first_x(), y = row_y();
    if (x0 >= width || y >= height) return;
    PIXEL total[ITEMS];
    for (int k = 0; k < ITEMS; ++k) total[k] = PIXEL(0.0);
    if (y >= RADIUS && y + RADIUS < height) {  // interior: the same taps, same order, unclamped
        for (int j = 0; j < TAPS; ++j)
            for (int k = 0; k < ITEMS; ++k) total[k] += WEIGHT(j) * LOAD(min(x0 + k, width - 1), y + j - RADIUS);
    } else {
        for (int j = 0; j < TAPS; ++j) {
            const int yy = clamp_index(y + j - RADIUS, height);
            for (int k = 0; k < ITEMS; ++k) total[k] += WEIGHT(j) * LOAD(min(x0 + k, width - 1), yy);
        }
    }
    for (int k = 0; k < ITEMS; ++k)
        if (x0 + k < width) STORE(x0 + k, y, total[k]);
}

#elif defined(KERNEL_ROWS_LOCAL)
// separable-local: stage the group's rows (GROUP_X * ITEMS pixels) plus a RADIUS apron each
// side (clamped) in shared memory. Every invocation loads before the barrier, edge ones
// included, so none skips it.
#define TILE_W (GROUP_X * ITEMS + 2 * RADIUS)
shared PIXEL tile[GROUP_Y][TILE_W];

void main() {
    const int lx = int(gl_LocalInvocationID.x), ly = int(gl_LocalInvocationID.y);
    const int tile_x0 = int(gl_WorkGroupID.x) * GROUP_X * ITEMS - RADIUS;
    const int y = min(row_y(), height - 1);
    for (int i = lx; i < TILE_W; i += GROUP_X) tile[ly][i] = LOAD(clamp_index(tile_x0 + i, width), y);
    memoryBarrierShared();
    barrier();
    const int x0 = first_x();
    if (x0 >= width || row_y() >= height) return;
    for (int i = 0; i < WINDOW; ++i) win[i] = tile[ly][lx * ITEMS + i];
    store_window(x0, y);
}

#elif defined(KERNEL_COLUMNS_LOCAL)
#define TILE_W (GROUP_X * ITEMS)
shared PIXEL tile[GROUP_Y + 2 * RADIUS][TILE_W];

void main() {
    const int lx = int(gl_LocalInvocationID.x), ly = int(gl_LocalInvocationID.y);
    const int tile_x0 = int(gl_WorkGroupID.x) * TILE_W, y0 = int(gl_WorkGroupID.y) * GROUP_Y - RADIUS;
    for (int j = ly; j < GROUP_Y + 2 * RADIUS; j += GROUP_Y)
        for (int i = lx; i < TILE_W; i += GROUP_X)
            tile[j][i] = LOAD(min(tile_x0 + i, width - 1), clamp_index(y0 + j, height));
    memoryBarrierShared();
    barrier();
    const int x0 = first_x(), y = row_y();
    if (x0 >= width || y >= height) return;
    for (int k = 0; k < ITEMS; ++k) {
        if (x0 + k >= width) break;
        PIXEL total = PIXEL(0.0);
        for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * tile[ly + j][lx * ITEMS + k];
        STORE(x0 + k, y, total);
    }
}

#elif defined(KERNEL_FUSED_LOCAL)
// fused-local: one dispatch, both passes through shared memory (as blur.cl's blur_fused_local):
// stage the tile plus a four-sided apron, blur the rows of the whole band, then the columns.
#define FUSED_W (GROUP_X * ITEMS + 2 * RADIUS)
#define FUSED_H (GROUP_Y + 2 * RADIUS)
shared PIXEL tile[FUSED_H][FUSED_W];
shared PIXEL rows[FUSED_H][GROUP_X * ITEMS];

void main() {
    const int lx = int(gl_LocalInvocationID.x), ly = int(gl_LocalInvocationID.y);
    const int tile_x0 = int(gl_WorkGroupID.x) * GROUP_X * ITEMS - RADIUS;
    const int tile_y0 = int(gl_WorkGroupID.y) * GROUP_Y - RADIUS;
    for (int j = ly; j < FUSED_H; j += GROUP_Y)
        for (int i = lx; i < FUSED_W; i += GROUP_X)
            tile[j][i] = LOAD(clamp_index(tile_x0 + i, width), clamp_index(tile_y0 + j, height));
    barrier();
    for (int j = ly; j < FUSED_H; j += GROUP_Y) {
        for (int i = 0; i < WINDOW; ++i) win[i] = tile[j][lx * ITEMS + i];
        for (int k = 0; k < ITEMS; ++k) rows[j][lx * ITEMS + k] = window_sum(k);
    }
    barrier();
    const int x0 = first_x(), y = row_y();
    if (x0 >= width || y >= height) return;
    for (int k = 0; k < ITEMS; ++k) {
        if (x0 + k >= width) break;
        PIXEL total = PIXEL(0.0);
        for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * rows[ly + j][lx * ITEMS + k];
        STORE(x0 + k, y, total);
    }
}

#elif defined(KERNEL_SLIDING_PRIVATE)
// sliding-private: one dispatch, no intermediate, no shared memory (as blur.cl's
// blur_sliding_private). Each invocation walks down STRIP_ROWS output rows for its ITEMS pixels,
// keeping the row blurs of the last TAPS input rows in a private ring of rows: per output row it
// blurs one new input row (KERNEL_ROWS's taps, same order) into the ring's oldest slot and sums
// the TAPS rows it holds from the oldest to the newest (KERNEL_COLUMNS's order), so the result
// matches separable-global's. A ring rather than shifting every row down: llvmpipe returned
// wrong sums from the shifting version for windows of 41 rows and more (r >= 20).
// window[(r + 1 + j) % TAPS][k] at strip row r: the row blur of input row y - RADIUS + j
PIXEL window[TAPS][ITEMS];

// Row blur of input row yy at x0..x0+ITEMS-1 into window[slot]: unclamped loads in the
// interior, clamped columns at the left and right edges (KERNEL_ROWS). The ITEMS outputs share
// one load of the WINDOW pixels (row_loads=shared), or each output loads its own TAPS (ROW_PER_TAP).
void blur_row_into(int slot, int x0, int yy) {
    const bool interior = x0 >= RADIUS && x0 + ITEMS - 1 + RADIUS < width;
#if ROW_PER_TAP
    for (int k = 0; k < ITEMS; ++k) {
        PIXEL total = PIXEL(0.0);
        for (int i = 0; i < TAPS; ++i) {
            const int x = x0 + k + i - RADIUS;
            total += WEIGHT(i) * LOAD(interior ? x : clamp_index(x, width), yy);
        }
        window[slot][k] = total;
    }
#else
    if (interior) {
        for (int i = 0; i < WINDOW; ++i) win[i] = LOAD(x0 + i - RADIUS, yy);
    } else {
        for (int i = 0; i < WINDOW; ++i) win[i] = LOAD(clamp_index(x0 + i - RADIUS, width), yy);
    }
    for (int k = 0; k < ITEMS; ++k) window[slot][k] = window_sum(k);
#endif
}

// The ring's slot indices. PHASED_RING 0: a running head, so every slot index is a runtime
// value. PHASED_RING 1 (the host's choice for NVIDIA's compiler): the strip goes TAPS rows a
// pass, strip row r writing slot r % TAPS = phase, and the phase loop has a constant bound, so
// once the loops unroll every index is a constant and the ring can stay in registers. The pragma
// tells NVIDIA's compiler to unroll every constant-bound loop (GLSL ignores unknown pragmas).
// Mesa unrolls the phases too and then spends minutes compiling vec4 rings, hence the choice.
#if PHASED_RING
#pragma optionNV(unroll all)
#endif
void main() {
    const int x0 = first_x(), y0 = row_y() * STRIP_ROWS;
    if (x0 >= width || y0 >= height) return;
    // rows y0 - RADIUS .. y0 + RADIUS - 1 into ring slots 1..TAPS-1; strip row 0 makes slot 1
    // the oldest
    for (int j = 1; j < TAPS; ++j) blur_row_into(j, x0, clamp_index(y0 - RADIUS + j - 1, height));
    const int y_end = min(y0 + STRIP_ROWS, height);
#if PHASED_RING
    for (int y_pass = y0; y_pass < y_end; y_pass += TAPS) {
        for (int phase = 0; phase < TAPS; ++phase) {
            const int y = y_pass + phase;
            if (y >= y_end) break;
            const int newest = phase, oldest = (phase + 1) % TAPS;
#else
    int head = 0;
    for (int y = y0; y < y_end; ++y) {
        {
            const int newest = head;
            head = head + 1 == TAPS ? 0 : head + 1;
            const int oldest = head;
#endif
            // the oldest row leaves; input row y + RADIUS takes its slot, and the sum runs from
            // the then oldest round to the newest
            blur_row_into(newest, x0, clamp_index(y + RADIUS, height));
            for (int k = 0; k < ITEMS; ++k) {
                if (x0 + k >= width) break;
                PIXEL total = PIXEL(0.0);
                int slot = oldest;
                for (int j = 0; j < TAPS; ++j) {
                    total += WEIGHT(j) * window[slot][k];
                    slot = slot + 1 == TAPS ? 0 : slot + 1;
                }
                STORE(x0 + k, y, total);
            }
        }
    }
}

#elif defined(KERNEL_ROWS_IMAGE)
// image: both passes read through the texture unit. texelFetch ignores the wrap mode, so the
// coordinates are clamped here (the texture is also set CLAMP_TO_EDGE / NEAREST). An RGBA8
// texture reads normalised: the column pass scales by OUT_SCALE at its store.
void main() {
    const int x0 = first_x(), y = row_y();
    if (x0 >= width || y >= height) return;
    for (int i = 0; i < WINDOW; ++i) win[i] = FETCH(clamp_index(x0 + i - RADIUS, width), y);
    store_window(x0, y);
}

#elif defined(KERNEL_COLUMNS_IMAGE)
void main() {
    const int x0 = first_x(), y = row_y();
    if (x0 >= width || y >= height) return;
    for (int k = 0; k < ITEMS; ++k) {
        if (x0 + k >= width) break;
        PIXEL total = PIXEL(0.0);
        for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * FETCH(x0 + k, clamp_index(y + j - RADIUS, height));
        STORE(x0 + k, y, total);
    }
}

#elif defined(KERNEL_ROWS_LINEAR)
// linear-sampling: MERGED bilinear fetches of (offset, weight) pairs, as blur.cl. The textures
// are LINEAR + CLAMP_TO_EDGE; texture() takes normalised coordinates at texel centres. The
// fractional positions differ per output, so neighbouring outputs share no fetch.
void main() {
    const int x0 = first_x(), y = row_y();
    if (x0 >= width || y >= height) return;
    const vec2 size = vec2(width, height);
    for (int k = 0; k < ITEMS; ++k) {
        if (x0 + k >= width) break;
        PIXEL total = PIXEL(0.0);
        for (int m = 0; m < MERGED; ++m)
            total += WEIGHT(2 * m + 1) * TEXEL(texture(src_tex, vec2(x0 + k + 0.5 + WEIGHT(2 * m), y + 0.5) / size));
        STORE(x0 + k, y, total);
    }
}

#elif defined(KERNEL_COLUMNS_LINEAR)
void main() {
    const int x0 = first_x(), y = row_y();
    if (x0 >= width || y >= height) return;
    const vec2 size = vec2(width, height);
    for (int k = 0; k < ITEMS; ++k) {
        if (x0 + k >= width) break;
        PIXEL total = PIXEL(0.0);
        for (int m = 0; m < MERGED; ++m)
            total += WEIGHT(2 * m + 1) * TEXEL(texture(src_tex, vec2(x0 + k + 0.5, y + 0.5 + WEIGHT(2 * m)) / size));
        STORE(x0 + k, y, total);
    }
}
#endif
