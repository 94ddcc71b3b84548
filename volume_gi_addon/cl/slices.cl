/* Irradiance slices (technique 1 of the talk): visibility of a planar light carried from the
 * slice nearest the light outward, each ray traced only to the previous slice.
 *
 * A stack is S slices of C channels (one per region of the light) of nx*ny texels, x-fastest:
 * index = i + nx*(j + ny*(c + C*s)).
 * Positions are in texel units: texel (i, j) covers [i, i+1) x [j, j+1), its centre is
 * (i + 0.5, j + 0.5). zrange[s] holds per texel of slab s (between slices s-1 and s) the
 * (min, max) light-space depth of the occluders in it, (1e30, -1e30) when empty; bounds[s] is
 * the box of occupied texels (i0, j0, i1, j1), i0 > i1 when the slab is empty. */
#include "common.h"

/* Bilinear read of one slice at centre-based texel coordinates g, clamped to the edge. */
inline float slice_bilinear(__global const float *slice, int nx, int ny, float2 g)
{
    g = clamp(g, (float2)(0.0f), (float2)((float)(nx - 1), (float)(ny - 1)));
    int2 i0 = min(convert_int2(g), (int2)(nx - 1, ny - 1));  /* g >= 0: truncation = floor */
    int2 i1 = min(i0 + 1, (int2)(nx - 1, ny - 1));
    float2 f = g - convert_float2(i0);
    float a = slice[i0.x + nx * i0.y], b = slice[i1.x + nx * i0.y];
    float c = slice[i0.x + nx * i1.y], d = slice[i1.x + nx * i1.y];
    return mix(mix(a, b, f.x), mix(c, d, f.x), f.y);
}

/* One slice s >= 1. The light is split into `regions` equal parts, each with its own
 * visibility channel (channel c of slice s is the plane c + regions*s); texel centre a at
 * depth w_s shoots `per_region` rays at points of each part, samples[sample_offset ..] in
 * texel units on the light's plane (depth 0), region-major. A ray reaches slice s-1 at
 * b = a + (sample - a) * delta / w_s. Along a -> b it takes n evenly spaced samples, about
 * two per texel crossed (at most max_march), so consecutive samples' depth windows (+-tol)
 * tile the slab and thin occluders are not stepped over. A sample inside a texel whose
 * [zmin, zmax] holds its depth blocks the ray; an unblocked ray returns slice s-1's
 * visibility of the same region at b (bilinear). Each channel: mean over its rays. */
__kernel void propagate(__global float *vis, __global const float2 *zrange,
                        __global const int4 *bounds, __global const float2 *samples,
                        int regions, int per_region, int sample_offset, int s, int nx, int ny,
                        float w_s, float delta, int max_march)
{
    int gid = get_global_id(0);
    int plane = nx * ny;
    if (gid >= plane) return;
    int i = gid % nx, j = gid / nx;
    float2 a = (float2)((float)i + 0.5f, (float)j + 0.5f);
    float f = delta / w_s;
    int4 bb = bounds[s];
    __global const float2 *zr = zrange + (size_t)s * plane;
    for (int c = 0; c < regions; ++c) {
        __global const float *prev = vis + (size_t)((s - 1) * regions + c) * plane;
        float sum = 0.0f;
        for (int r = 0; r < per_region; ++r) {
            float2 b = a + (samples[sample_offset + c * per_region + r] - a) * f;
            bool blocked = false;
            float2 lo = floor(fmin(a, b)), hi = floor(fmax(a, b));
            if (bb.x <= bb.z && hi.x >= (float)bb.x && lo.x <= (float)bb.z &&
                hi.y >= (float)bb.y && lo.y <= (float)bb.w) {
                int n = clamp((int)ceil(2.0f * length(b - a)) + 1, 2, max_march);
                float step = 1.0f / (float)(n - 1);
                float tol = 0.5f * delta * step;
                for (int k = 0; k < n && !blocked; ++k) {
                    float t = (float)k * step;
                    float2 p = floor(a + (b - a) * t);
                    if (p.x < 0.0f || p.y < 0.0f || p.x >= (float)nx || p.y >= (float)ny)
                        continue;
                    float2 z = zr[(int)p.x + nx * (int)p.y];
                    float d = w_s - delta * t;
                    blocked = d >= z.x - tol && d <= z.y + tol;
                }
            }
            if (!blocked) sum += slice_bilinear(prev, nx, ny, b - 0.5f);
        }
        vis[(size_t)(s * regions + c) * plane + gid] = sum / (float)per_region;
    }
}

/* Trilinear read of the stack at coords[gid] = (centre-based texel x, y, slice index),
 * clamped to the stack (receivers are fitted inside it), averaged over the light's regions
 * (equal areas). */
__kernel void lookup(__global const float *vis, __global const float4 *coords, int n, int nx,
                     int ny, int ns, int regions, __global float *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float3 c = coords[gid].xyz;
    float z = clamp(c.z, 0.0f, (float)(ns - 1));
    int s0 = min((int)z, ns - 1), s1 = min(s0 + 1, ns - 1);
    int plane = nx * ny;
    float total = 0.0f;
    for (int r = 0; r < regions; ++r) {
        float a = slice_bilinear(vis + (size_t)(s0 * regions + r) * plane, nx, ny, c.xy);
        float b = slice_bilinear(vis + (size_t)(s1 * regions + r) * plane, nx, ny, c.xy);
        total += mix(a, b, z - (float)s0);
    }
    out[gid] = total / (float)regions;
}
