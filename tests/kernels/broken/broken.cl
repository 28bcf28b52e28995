// A kernel with a deliberate syntax error: the contract test expects a KernelBuildError.
__kernel void broken(__global float* out) {
    out[get_global_id(0)] = 1.0f +;
}
