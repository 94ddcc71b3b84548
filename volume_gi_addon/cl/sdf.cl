/* Signed distance volume from triangles: exact distances in a narrow band, closest points
 * swept outward, sign from a flood fill from the border. Positive inside, negative outside,
 * as in the talk. */
#pragma OPENCL EXTENSION cl_khr_int64_base_atomics : enable
#pragma OPENCL EXTENSION cl_khr_int64_extended_atomics : enable

#include "common.h"

/* Narrow band, pass 1 of 2: one work-item per triangle visits the voxels whose centres lie
 * within `band` of it (per row of its bounding box, only the x-range that the plane allows)
 * and keeps, per voxel, the least (distance, triangle) as one 64-bit key: the float bits of
 * a non-negative distance order like the float, so atom_min picks the closest triangle, the
 * lowest index on a tie, whatever order the work-items run in. No host-side binning. */
__kernel void band_scatter(__global const float *tris, int tri_count, int4 dims,
                           float4 origin_h, float band, __global ulong *key)
{
    int t = get_global_id(0);
    if (t >= tri_count) return;
    float3 a = triangle_corner(tris, t, 0), b = triangle_corner(tris, t, 1),
           c = triangle_corner(tris, t, 2);
    float h = origin_h.w;
    float3 lo = (fmin(a, fmin(b, c)) - band - origin_h.xyz) / h - 0.5f;
    float3 hi = (fmax(a, fmax(b, c)) + band - origin_h.xyz) / h - 0.5f;
    int3 i0 = max(convert_int3_rtp(lo), (int3)(0));
    int3 i1 = min(convert_int3_rtn(hi), dims.xyz - 1);
    float3 n = normalize(cross(b - a, c - a));
    for (int z = i0.z; z <= i1.z; ++z) {
        for (int y = i0.y; y <= i1.y; ++y) {
            /* |n . (p(x) - a)| <= band is an interval of x along this row. */
            float c0 = dot(voxel_centre((int3)(0, y, z), origin_h) - a, n);
            int x0 = i0.x, x1 = i1.x;
            if (fabs(n.x) > 1e-6f) {
                float u = (-band - c0) / (n.x * h), w = (band - c0) / (n.x * h);
                x0 = max(x0, convert_int_rtp(fmin(u, w)));
                x1 = min(x1, convert_int_rtn(fmax(u, w)));
            } else if (fabs(c0) > band) {
                continue;
            }
            for (int x = x0; x <= x1; ++x) {
                int3 v = (int3)(x, y, z);
                float3 p = voxel_centre(v, origin_h);
                float d = distance(p, closest_on_triangle(p, a, b, c));
                if (d <= band)
                    atom_min(&key[voxel_index(v, dims)], ((ulong)as_uint(d) << 32) | (ulong)t);
            }
        }
    }
}

/* Narrow band, pass 2: unpack each voxel's key into its closest point and distance.
 * seed.xyz = closest surface point, seed.w = distance (FAR_AWAY beyond the band);
 * seed_tri = that triangle or -1. */
__kernel void band_resolve(__global const ulong *key, __global const float *tris, int4 dims,
                           float4 origin_h, __global float4 *seed, __global int *seed_tri)
{
    int idx = get_global_id(0);
    if (idx >= dims.x * dims.y * dims.z) return;
    int3 v = (int3)(idx % dims.x, (idx / dims.x) % dims.y, idx / (dims.x * dims.y));
    float3 p = voxel_centre(v, origin_h);
    ulong k = key[idx];
    if (k == ULONG_MAX) {
        seed[idx] = (float4)(p, FAR_AWAY);
        seed_tri[idx] = -1;
        return;
    }
    int t = (int)(k & 0xffffffffUL);
    float3 q = closest_on_triangle(p, triangle_corner(tris, t, 0), triangle_corner(tris, t, 1),
                                   triangle_corner(tris, t, 2));
    seed[idx] = (float4)(q, as_float((uint)(k >> 32)));
    seed_tri[idx] = t;
}

/* First voxel of line `line` along `axis` (lines are numbered over the other two axes),
 * and the index stride between neighbours along it. */
inline int3 line_start(int line, int axis, int4 dims)
{
    if (axis == 0) return (int3)(0, line % dims.y, line / dims.y);
    if (axis == 1) return (int3)(line % dims.x, 0, line / dims.x);
    return (int3)(line % dims.x, line / dims.x, 0);
}

inline int axis_stride(int axis, int4 dims) { return axis == 0 ? 1 : (axis == 1 ? dims.x : dims.x * dims.y); }

inline int axis_length(int axis, int4 dims) { return axis == 0 ? dims.x : (axis == 1 ? dims.y : dims.z); }

/* Danielsson-style vector propagation: each voxel along a line offers its closest surface
 * point to the next one. Six passes (x+, x-, y+, y-, z+, z-) carry closest points across the
 * grid in O(voxels); candidate distances are exact, only the choice can be suboptimal. */
__kernel void sweep_closest(__global float4 *seed, __global int *seed_tri, int4 dims,
                            float4 origin_h, int axis, int dir, int lines)
{
    int line = get_global_id(0);
    if (line >= lines) return;
    int n = axis_length(axis, dims), stride = axis_stride(axis, dims);
    int3 v0 = line_start(line, axis, dims);
    int base = voxel_index(v0, dims);
    float3 p0 = voxel_centre(v0, origin_h);
    float3 along = (float3)(axis == 0, axis == 1, axis == 2) * origin_h.w;
    float4 prev = (float4)(0.0f, 0.0f, 0.0f, FAR_AWAY);
    int prev_tri = -1;
    for (int s = 0; s < n; ++s) {
        int t = dir > 0 ? s : n - 1 - s;
        int idx = base + t * stride;
        float4 cur = seed[idx];
        int cur_tri = seed_tri[idx];
        if (prev_tri >= 0) {
            float d = distance(p0 + (float)t * along, prev.xyz);
            if (d < cur.w) {
                cur = (float4)(prev.xyz, d);
                cur_tri = prev_tri;
                seed[idx] = cur;
                seed_tri[idx] = cur_tri;
            }
        }
        prev = cur;
        prev_tri = cur_tri;
    }
}

#define UNKNOWN 0
#define BLOCKED 1
#define OUTSIDE 2

/* Voxels within `clearance` (0.6 voxel, sdf.CLEARANCE) of a surface block the flood: a
 * segment between two neighbouring centres that crosses a surface has one end within h/2 of
 * it, and the extra tenth keeps the seal when a surface lies midway to rounding. */
__kernel void flood_init(__global const float4 *seed, int4 dims, float clearance,
                         __global uchar *label)
{
    int idx = get_global_id(0);
    if (idx >= dims.x * dims.y * dims.z) return;
    int3 v = (int3)(idx % dims.x, (idx / dims.x) % dims.y, idx / (dims.x * dims.y));
    bool border = v.x == 0 || v.y == 0 || v.z == 0 || v.x == dims.x - 1 ||
                  v.y == dims.y - 1 || v.z == dims.z - 1;
    uchar l = seed[idx].w <= clearance ? BLOCKED : UNKNOWN;
    label[idx] = (l == UNKNOWN && border) ? OUTSIDE : l;
}

/* Outside spreads along a line through unknown voxels; the host repeats the six sweeps
 * until a round changes nothing (a few rounds, however concave the scene). */
__kernel void flood_sweep(__global uchar *label, int4 dims, int axis, int dir, int lines,
                          __global int *changed)
{
    int line = get_global_id(0);
    if (line >= lines) return;
    int n = axis_length(axis, dims), stride = axis_stride(axis, dims);
    int base = voxel_index(line_start(line, axis, dims), dims);
    bool outside = false;
    int any = 0;
    for (int s = 0; s < n; ++s) {
        int idx = base + (dir > 0 ? s : n - 1 - s) * stride;
        uchar l = label[idx];
        if (l == UNKNOWN && outside) { label[idx] = OUTSIDE; l = OUTSIDE; any = 1; }
        outside = l == OUTSIDE;
    }
    if (any) *changed = 1;
}

/* Connected free space (docs/design.md, Reach). A free voxel (no surface within the
 * clearance: the band key at that radius is unset) starts with its own index, a blocked one
 * with -1. */
__kernel void component_init(__global const ulong *key, int voxels, __global int *label)
{
    int idx = get_global_id(0);
    if (idx >= voxels) return;
    label[idx] = key[idx] == ULONG_MAX ? idx : -1;
}

/* Each sweep carries the least index along runs of free voxels; the host repeats the six
 * sweeps until a round changes nothing, when every free voxel holds the least index of its
 * 6-connected component. */
__kernel void component_sweep(__global int *label, int4 dims, int axis, int dir, int lines,
                              __global int *changed)
{
    int line = get_global_id(0);
    if (line >= lines) return;
    int n = axis_length(axis, dims), stride = axis_stride(axis, dims);
    int base = voxel_index(line_start(line, axis, dims), dims);
    int carry = -1, any = 0;
    for (int s = 0; s < n; ++s) {
        int idx = base + (dir > 0 ? s : n - 1 - s) * stride;
        int l = label[idx];
        if (l < 0) { carry = -1; continue; }
        if (carry >= 0 && carry < l) { label[idx] = carry; l = carry; any = 1; }
        carry = l;
    }
    if (any) *changed = 1;
}

/* Pointer jumping between sweep rounds: a free voxel's label is the index of a voxel of its
 * component with a label no larger, so following labels to where they stop reaches a smaller
 * one of the same component. Labels met mid-way may be updated by other work-items; every
 * value read is still such an index, so the chase stays in the component and ends. With it
 * the sweeps settle in a few rounds where a component winds around many obstacles. */
__kernel void component_jump(__global int *label, int voxels)
{
    int idx = get_global_id(0);
    if (idx >= voxels) return;
    int l = label[idx];
    if (l < 0) return;
    for (int m = label[l]; m < l; m = label[l]) l = m;
    label[idx] = l;
}

/* Trilinear weights of the 8 voxels around q that are free, summed (.y), and of those in
 * the `count` components `wanted` (.x). Each free voxel counts at least a little, so a point
 * on a plane of blocked centres reads the free ones beyond. Points beyond the grid read its
 * border. */
inline float2 reach_sample(__global const int *label, int4 dims, float4 origin_h, float3 q,
                           __global const int *wanted, int count)
{
    float3 c = (q - origin_h.xyz) / origin_h.w - 0.5f;
    float3 b = floor(c), f = c - b;
    int3 base = convert_int3(b);
    float2 sum = (float2)(0.0f);
    for (int k = 0; k < 8; ++k) {
        int3 o = (int3)(k & 1, (k >> 1) & 1, k >> 2);
        int l = label[voxel_index(clamp(base + o, (int3)(0), dims.xyz - 1), dims)];
        if (l < 0) continue;
        float wx = o.x ? f.x : 1.0f - f.x, wy = o.y ? f.y : 1.0f - f.y,
              wz = o.z ? f.z : 1.0f - f.z;
        float weight = wx * wy * wz + 1e-3f;
        sum.y += weight;
        for (int j = 0; j < count; ++j)
            if (wanted[j] == l) { sum.x += weight; break; }
    }
    return sum;
}

/* Reach (docs/design.md, Reach): per receiver, the share of its side of its surface in the
 * components `wanted`. That side is read `offset` voxels along the normal, for offsets 1,
 * 1.5 and 2 until some voxel around is free, at the point and half a voxel to either side
 * along two tangents: the most-reached of those five, so a receiver on a contact line (its
 * point on the surface of the object it touches) stays lit, as a path tracer has it. 1 where
 * no voxel near is free (the grid cannot tell). */
__kernel void reach_share(__global const int *label, int4 dims, float4 origin_h,
                          __global const float4 *points, __global const float4 *normals, int n,
                          __global const int *wanted, int count, __global float *out)
{
    int i = get_global_id(0);
    if (i >= n) return;
    float3 p = points[i].xyz, nrm = normals[i].xyz;
    float3 t1 = normalize(cross(nrm, fabs(nrm.x) < 0.6f ? (float3)(1, 0, 0) : (float3)(0, 1, 0)));
    float3 t2 = cross(nrm, t1);
    float h = origin_h.w, share = 1.0f;
    const float3 side[5] = {(float3)(0.0f), t1, -t1, t2, -t2};
    for (int s = 0; s < 3; ++s) {
        float3 q = p + (1.0f + 0.5f * s) * h * nrm;
        float most = -1.0f;
        for (int k = 0; k < 5; ++k) {
            float2 r = reach_sample(label, dims, origin_h, q + 0.5f * h * side[k], wanted,
                                    count);
            if (r.y > 0.0f) most = fmax(most, r.x / r.y);
        }
        if (most >= 0.0f) { share = most; break; }
    }
    out[i] = share;
}

/* Does segment p -> q cross the plane through o of unit normal n where it passes within
 * `reach` (metres) of o? Ends within eps of the plane are not across it, so a voxel centre
 * lying on a surface joins its neighbours on either side. */
inline bool crosses_near(float3 p, float3 q, float3 n, float3 o, float reach, float eps)
{
    float dp = dot(p - o, n), dq = dot(q - o, n);
    if (!((dp > eps && dq < -eps) || (dp < -eps && dq > eps))) return false;
    return distance(p + (dp / (dp - dq)) * (q - p), o) <= reach;
}

/* A blocked voxel is inside when the straight way to an enclosed neighbour crosses no
 * surface: not the plane of its own closest point, nor that of any of the 26 around it near
 * their closest points (every surface between neighbouring centres passes within 1.75 voxels
 * of one). The winding plays no part (docs/design.md, Sky light), so a mirrored or
 * inward-wound solid has the same inside. */
inline bool joins_enclosed(int3 v, __global const float4 *seed, __global const int *seed_tri,
                           __global const uchar *label, __global const float *tris, int4 dims,
                           float4 origin_h)
{
    int3 lo = max(v - 1, (int3)(0)), hi = min(v + 1, dims.xyz - 1);
    bool enclosed = false;
    for (int z = lo.z; z <= hi.z; ++z)
        for (int y = lo.y; y <= hi.y; ++y)
            for (int x = lo.x; x <= hi.x; ++x)
                enclosed |= label[voxel_index((int3)(x, y, z), dims)] == UNKNOWN;
    if (!enclosed) return false;
    /* The planes: each neighbour's closest point and its triangle's unit normal, once; its
     * own first, the one that most often lies between. */
    float3 plane_n[27], plane_o[27];
    float plane_reach[27];
    int planes = 0, own = voxel_index(v, dims);
    float eps = 1e-3f * origin_h.w;
    for (int k = -1; k < 27; ++k) {
        int3 c = k < 0 ? v : v + (int3)(k % 3 - 1, (k / 3) % 3 - 1, k / 9 - 1);
        if (any(c < lo) || any(c > hi)) continue;
        int w = voxel_index(c, dims), t = seed_tri[w];
        if (t < 0 || (k >= 0 && w == own)) continue;
        float3 a = triangle_corner(tris, t, 0);
        float3 n = cross(triangle_corner(tris, t, 1) - a, triangle_corner(tris, t, 2) - a);
        float len = length(n);
        if (len == 0.0f) continue;
        plane_n[planes] = n / len;
        plane_o[planes] = seed[w].xyz;
        plane_reach[planes++] = k < 0 ? FAR_AWAY : 1.75f * origin_h.w;
    }
    float3 p = voxel_centre(v, origin_h);
    for (int z = lo.z; z <= hi.z; ++z)
        for (int y = lo.y; y <= hi.y; ++y)
            for (int x = lo.x; x <= hi.x; ++x) {
                int3 u = (int3)(x, y, z);
                if (label[voxel_index(u, dims)] != UNKNOWN) continue;
                float3 q = voxel_centre(u, origin_h);
                bool crossed = false;
                for (int k = 0; k < planes && !crossed; ++k)
                    crossed = crosses_near(p, q, plane_n[k], plane_o[k], plane_reach[k], eps);
                if (!crossed) return true;
            }
    return false;
}

/* Sign and colour channels. Unknown voxels the flood never reached are inside. A blocked
 * voxel (within the clearance of a surface) is inside when it joins an enclosed neighbour
 * (joins_enclosed): so open sheets and slabs thinner than a voxel, which enclose nothing,
 * stay unsigned (negative on both sides) instead of growing a false interior.
 * out = (SDF - bleed*albedo.rgb, SDF), in metres, its magnitude at most `far`. */
__kernel void finalize_sdf(__global const float4 *seed, __global const int *seed_tri,
                           __global const uchar *label, __global const float *tris,
                           __global const float *albedo, int4 dims, float4 origin_h,
                           float bleed, float far, __global float4 *out)
{
    int idx = get_global_id(0);
    if (idx >= dims.x * dims.y * dims.z) return;
    int3 v = (int3)(idx % dims.x, (idx / dims.x) % dims.y, idx / (dims.x * dims.y));
    float4 s = seed[idx];
    int t = seed_tri[idx];
    uchar l = label[idx];
    bool inside = l == UNKNOWN;
    if (l == BLOCKED && t >= 0)
        inside = joins_enclosed(v, seed, seed_tri, label, tris, dims, origin_h);
    float d = inside ? fmin(s.w, far) : -fmin(s.w, far);
    float3 rgb = t >= 0 ? vload3(t, albedo) : (float3)(0.0f);
    out[idx] = (float4)(d - bleed * rgb, d);
}

/* One level of the blurred pyramid: coarse voxel j averages fine voxels 2j-1 .. 2j+2 with
 * weights 1 3 3 1 per axis (a tent the width of two coarse voxels, centred on j). Each level
 * is both half the resolution and blurrier, as the talk's mips. Taps beyond the grid read
 * empty space, as the sky trace does: the edge value minus the distance past the edge
 * (replicating the edge instead would make the coarse levels see a wall at the border). */
__kernel void downsample(__global float4 *pyramid, int fine_offset, int4 fdims, float fine_h,
                         int coarse_offset, int4 cdims)
{
    int idx = get_global_id(0);
    if (idx >= cdims.x * cdims.y * cdims.z) return;
    int3 c = (int3)(idx % cdims.x, (idx / cdims.x) % cdims.y, idx / (cdims.x * cdims.y));
    __global const float4 *fine = pyramid + fine_offset;
    const float w[4] = {1.0f, 3.0f, 3.0f, 1.0f};
    float4 sum = (float4)(0.0f);
    for (int k = 0; k < 4; ++k) {
        int z = 2 * c.z - 1 + k, zc = clamp(z, 0, fdims.z - 1);
        for (int j = 0; j < 4; ++j) {
            int y = 2 * c.y - 1 + j, yc = clamp(y, 0, fdims.y - 1);
            float wzy = w[k] * w[j];
            for (int i = 0; i < 4; ++i) {
                int x = 2 * c.x - 1 + i, xc = clamp(x, 0, fdims.x - 1);
                float past = fine_h * length(convert_float3((int3)(x - xc, y - yc, z - zc)));
                sum += (wzy * w[i]) * (fine[voxel_index((int3)(xc, yc, zc), fdims)] - past);
            }
        }
    }
    pyramid[coarse_offset + idx] = sum * (1.0f / 512.0f);
}
