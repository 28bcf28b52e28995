#version 430
// A shader with a deliberate syntax error: the contract test expects a KernelBuildError.
layout(local_size_x = 1) in;
layout(std430, binding = 0) buffer Out { float out_values[]; };
void main() { out_values[0] = 1.0 +; }
