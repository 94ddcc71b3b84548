/* SDF sky light (technique 2 of the talk): cone traces through a blurred SDF pyramid. */
#include "common.h"

#define CONTACT_K 4.0f

/* Trilinear read of pyramid level `lv` at world point p, in metres. Beyond the grid there is
 * no geometry (the grid holds every occluder plus a margin), so the SDF keeps falling off
 * with the distance from the grid: S(p) = S(clamped p) - |p - clamped p|. */
inline float4 sample_level(__global const float4 *pyramid, __global const int4 *levels, int lv,
                           float4 origin_h, float3 grid_hi, float3 p)
{
    int4 L = levels[lv];  /* xyz = dims, w = offset into the pyramid buffer */
    float3 pc = clamp(p, origin_h.xyz, grid_hi);
    float hl = origin_h.w * (float)(1 << lv);
    float3 u = (pc - origin_h.xyz) / hl - 0.5f;
    float3 hi = convert_float3(L.xyz - 1);
    u = clamp(u, (float3)(0.0f), hi);
    int3 i0 = min(convert_int3(floor(u)), L.xyz - 1);
    int3 i1 = min(i0 + 1, L.xyz - 1);
    float3 f = u - convert_float3(i0);
    __global const float4 *g = pyramid + L.w;
    int sx = 1, sy = L.x, sz = L.x * L.y;
    int b0 = i0.x + sy * i0.y + sz * i0.z;
    int dx = (i1.x - i0.x) * sx, dy = (i1.y - i0.y) * sy, dz = (i1.z - i0.z) * sz;
    float4 c00 = mix(g[b0], g[b0 + dx], f.x);
    float4 c10 = mix(g[b0 + dy], g[b0 + dy + dx], f.x);
    float4 c01 = mix(g[b0 + dz], g[b0 + dz + dx], f.x);
    float4 c11 = mix(g[b0 + dz + dy], g[b0 + dz + dy + dx], f.x);
    float4 s = mix(mix(c00, c10, f.y), mix(c01, c11, f.y), f.z);
    return s - distance(p, pc);
}

/* Per receiver: N' = normalize(N + skew*Z); cone 0 runs along N', cones 1.. sit on a ring
 * `cone_cos` from N'. Sample i of a cone is d_i = d0 * 2^i voxels out and reads level i.
 * The talk sums SDF(P + d N) + d, which is 0 when nothing is near; we measure against the
 * receiver's own tangent plane instead (expected SDF = -(offset + d_i * N.dir) voxels), so
 * tilting a cone toward the sky does not make a flat surface shade itself. Each cone gives
 * exp(-k * sum max(0, excess)) per channel; cones are averaged with weight N.dir, which
 * approaches cosine-weighted sky visibility (Cycles' diffuse direct bake under a uniform sky).
 * out.xyz = visibility per channel (multiply by the sky colour on the host). */
__kernel void sky_trace(__global const float4 *points, __global const float4 *normals, int n,
                        __global const float4 *pyramid, __global const int4 *levels,
                        int level_count, float4 origin_h, float4 grid_hi, float k, float d0,
                        int steps, float skew, int cones, float cone_cos, float offset,
                        __global float4 *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float h = origin_h.w;
    float3 N = normals[gid].xyz;
    float3 P = points[gid].xyz + (offset * h) * N;
    float3 axis = N + (float3)(0.0f, 0.0f, skew);
    axis = dot(axis, axis) > 1e-8f ? normalize(axis) : N;
    /* An orthonormal frame around the cone axis (Duff et al. 2017, branch-free). */
    float sgn = axis.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (sgn + axis.z), b = axis.x * axis.y * a;
    float3 T = (float3)(1.0f + sgn * axis.x * axis.x * a, sgn * b, -sgn * axis.x);
    float3 B = (float3)(b, sgn + axis.y * axis.y * a, -axis.y);
    float cone_sin = sqrt(max(0.0f, 1.0f - cone_cos * cone_cos));
    float3 total = (float3)(0.0f);
    float weight = 0.0f;
    for (int c = 0; c < cones; ++c) {
        float3 dir = axis;
        if (c > 0) {
            float phi = 6.28318530718f * (float)(c - 1) / (float)(cones - 1);
            dir = cone_cos * axis + cone_sin * (cos(phi) * T + sin(phi) * B);
        }
        float facing = dot(dir, N);
        if (facing <= 0.0f) continue;
        float3 excess = (float3)(0.0f);
        float d = d0;
        for (int i = 0; i < steps; ++i, d *= 2.0f) {
            float4 s = sample_level(pyramid, levels, min(i, level_count - 1), origin_h,
                                    grid_hi.xyz, P + (d * h) * dir);
            excess += fmax(s.xyz / h + offset + d * facing, 0.0f);
        }
        total += facing * exp(-k * excess);
        weight += facing;
    }
    /* A face pressed onto another object starts its trace inside it, where every cone then
     * runs on through empty space beyond a thin slab and sees sky. Its own start point tells:
     * on an open surface S(P) = -offset, inside something it is higher. CONTACT_K = 4 per
     * voxel of excess (measured on the demo scene: relative RMSE vs Cycles 0.296 -> 0.259). */
    float4 start = sample_level(pyramid, levels, 0, origin_h, grid_hi.xyz, P);
    float3 contact = exp(-CONTACT_K * fmax(start.xyz / h + offset, 0.0f));
    out[gid] = (float4)(weight > 0.0f ? contact * total / weight : (float3)(0.0f), 1.0f);
}

/* Long-range sky visibility (docs/design.md, Traced cones). `cones` cones about
 * the receiver's normal, cosine-distributed (a fixed spiral: cone c at u = (c + 1/2)/cones,
 * phi = c * golden angle), each of the half-angle that tiles the hemisphere, are sphere
 * traced through the finest SDF level until they leave the grid, where the sky is. A cone's
 * visibility is the least over its steps of (d - hit) / (t tan), d the distance to the
 * nearest surface (every surface, open sheets included, counts as `hit` voxels thick): the
 * cone occlusion of Unreal's distance-field AO, but run to the scene's bounds, so a closed
 * room is dark however large. A step where no surface is nearer than the receiver's own
 * tangent plane occludes nothing (grazing cones would otherwise shade a flat floor). Steps are d - h/2 long (at least h/2): with distances good to
 * about h/2 no step crosses a surface. Channels: the SDF's colour-bled distances. */
__kernel void sky_traced(__global const float4 *points, __global const float4 *normals, int n,
                         __global const float4 *pyramid, __global const int4 *levels,
                         float4 origin_h, float4 grid_hi, int cones, float start, float hit,
                         int max_steps, __global float4 *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float h = origin_h.w;
    float3 N = normals[gid].xyz;
    float3 P = points[gid].xyz + (start * h) * N;
    float sgn = N.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (sgn + N.z), b = N.x * N.y * a;
    float3 T = (float3)(1.0f + sgn * N.x * N.x * a, sgn * b, -sgn * N.x);
    float3 B = (float3)(b, sgn + N.y * N.y * a, -N.y);
    float cos_half = 1.0f - 1.0f / (float)cones;  /* 2 pi (1 - cos) = 2 pi / cones */
    float tan_half = sqrt(1.0f - cos_half * cos_half) / cos_half;
    float3 lo = origin_h.xyz, hi3 = grid_hi.xyz;
    float3 total = (float3)(0.0f);
    for (int c = 0; c < cones; ++c) {
        float u = ((float)c + 0.5f) / (float)cones;
        float phi = 2.39996322973f * (float)c;
        float r = sqrt(u);
        float3 dir = r * cos(phi) * T + r * sin(phi) * B + sqrt(1.0f - u) * N;
        float3 vis = (float3)(1.0f);
        float t = 0.0f;
        for (int i = 0; i < max_steps; ++i) {
            float3 p = P + t * dir;
            if (any(p < lo) || any(p > hi3)) break;
            float4 s = sample_level(pyramid, levels, 0, origin_h, hi3, p);
            float3 d = -s.xyz;  /* distance outside, per channel (positive inside is solid) */
            /* No nearer than the receiver's own tangent plane: nothing but its own surface
             * (or one curving away) is there, which must not shade it. */
            float plane = start * h + t * dot(dir, N) - 0.25f * h;
            /* The share of the cone's disc (radius t tan) beyond a surface d - hit from its
             * axis: a half the axis touches it, none once the axis is in it. */
            float3 occ = clamp(0.5f + 0.5f * (d - hit * h) / (tan_half * fmax(t, h)), 0.0f, 1.0f);
            occ = select(occ, (float3)(0.0f), isless(d, (float3)(hit * h)));
            vis = fmin(vis, select(occ, (float3)(1.0f), isgreaterequal(d, (float3)(plane))));
            if (all(vis < 1e-3f)) break;
            t += fmax(-s.w - 0.5f * h, 0.5f * h);
        }
        total += vis;
    }
    float4 at = sample_level(pyramid, levels, 0, origin_h, hi3, P);
    float3 contact = exp(-CONTACT_K * fmax(at.xyz / h + start, 0.0f));
    out[gid] = (float4)(contact * total / (float)cones, 1.0f);
}
