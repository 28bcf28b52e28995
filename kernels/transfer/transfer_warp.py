"""transfer in NVIDIA Warp: the pattern fill a download is checked against and the overlap
pipeline's mix, as kernels/transfer/transfer.cl (uint32 arithmetic wraps in every API)."""

from __future__ import annotations

import warp as wp

PATTERN_MULTIPLIER = wp.constant(wp.uint32(2654435761))
MIX_MULTIPLIER = wp.constant(wp.uint32(747796405))
MIX_INCREMENT = wp.constant(wp.uint32(2891336453))


@wp.kernel
def fill_pattern(out: wp.array[wp.uint32], first: wp.uint32, seed: wp.uint32):
    i = wp.tid()
    out[i] = ((first + wp.uint32(i)) * PATTERN_MULTIPLIER) ^ seed


@wp.kernel
def mix_words(words_in: wp.array[wp.uint32], words_out: wp.array[wp.uint32], first: int):
    i = first + wp.tid()
    words_out[i] = words_in[i] * MIX_MULTIPLIER + MIX_INCREMENT
