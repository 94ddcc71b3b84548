/* Irradiance slices (technique 1 of the talk): visibility of a planar light carried from the
 * slice nearest the light outward, each ray traced only to the previous slice.
 *
 * Texel units: texel (i, j) covers [i, i+1] x [j, j+1], its centre is (i + 0.5, j + 0.5).
 * Slab s (1 <= s < S) lies between slices s-1 and s; zrange[s] holds per texel the
 * (min, max) light-space depth of the occluders in it, (1e30, -1e30) when empty (slab 0 always
 * is), index i + nx*(j + ny*s).
 *
 * Visibility planes are stored padded: plane p (p = c + C*s for channel c of slice s) has ny
 * rows of `stride` floats; texel (i, j) is at p*ny*stride + j*stride + PADX + i. Each row is
 * padded by PADX columns on the left and by (stride - PADX - nx) on the right that repeat its
 * edge value, so a bilinear read past the edge equals a clamped one, and rows can be read
 * with unaligned vector loads without bounds tests. stride = PADX + W*ceil(nx/W) + PADX. */
#include "common.h"

/* Built with -D from slices/stack.py (DEFINES): W texels of a row per propagate work-item,
 * PADX replicated edge columns on each side of a stored row, EMPTY_Z the zmin of an empty
 * texel, MAX_CROSSINGS surfaces kept per texel column for inside/outside. */
#if W != 16
#error "propagate reads a row block as one float16: W must be 16"
#endif
#define DEPTH_TOL 1e-3f /* of a slab: a ray ending on a slice plane meets what lies on it */

typedef float16 vecw;
typedef int16 ivecw;

/* Bilinear read of one stored plane at centre-based texel coordinates g, clamped to the
 * edge. `plane` points at texel (0, 0). */
inline float slice_bilinear(__global const float *plane, int stride, int nx, int ny, float2 g)
{
    g = clamp(g, (float2)(0.0f), (float2)((float)(nx - 1), (float)(ny - 1)));
    int2 i0 = min(convert_int2(g), (int2)(nx - 1, ny - 1));  /* g >= 0: truncation = floor */
    int2 i1 = min(i0 + 1, (int2)(nx - 1, ny - 1));
    float2 f = g - convert_float2(i0);
    float a = plane[i0.x + stride * i0.y], b = plane[i1.x + stride * i0.y];
    float c = plane[i0.x + stride * i1.y], d = plane[i1.x + stride * i1.y];
    return mix(mix(a, b, f.x), mix(c, d, f.x), f.y);
}

/* The part [t0, t1] of segment a + t d, t in [0, 1], inside texel column (or row) [k, k+1]
 * along one axis; t0 > t1 when it misses. */
inline float2 axis_span(float a, float d, float k)
{
    if (d == 0.0f)
        return (a >= k && a <= k + 1.0f) ? (float2)(0.0f, 1.0f) : (float2)(1.0f, 0.0f);
    float u = (k - a) / d, v = (k + 1.0f - a) / d;
    return (float2)(fmax(fmin(u, v), 0.0f), fmin(fmax(u, v), 1.0f));
}

/* Does the part of segment a + t d inside texel (c, r) (ty: its t-span in row r) meet the
 * texel's occluders, at the depths w_s - delta t it has there? */
inline bool texel_blocks(__global const float2 *zr, int nx, float2 a, float2 d, int c, int r,
                         float2 ty, float w_s, float delta, float tol)
{
    float2 tx = axis_span(a.x, d.x, (float)c);
    float t0 = fmax(tx.x, ty.x), t1 = fmin(tx.y, ty.y);
    if (t0 > t1) return false;
    float2 z = zr[c + nx * r];
    return z.x <= w_s - delta * t0 + tol && z.y >= w_s - delta * t1 - tol;
}

/* Does segment a -> b (texel units; depth w_s at a, w_s - delta at b) pass through an
 * occluder of the slab? Every texel the segment touches is tested once, with the depth
 * interval the segment has inside it against the texel's [zmin, zmax]: exact for the
 * rasterised slabs, however long the segment (rows are walked, then the columns the segment
 * spans within each row). Texels outside the grid hold nothing. */
inline bool segment_blocked(__global const float2 *zr, int nx, int ny, float2 a, float2 b,
                            float w_s, float delta)
{
    float2 d = b - a;
    float tol = DEPTH_TOL * delta;
    int ca = (int)floor(a.x), ra = (int)floor(a.y);
    /* The texel the ray starts in first: in a slab full of surface (a floor on the slice
     * plane, the inside of a solid) that settles it at once. */
    if (ca >= 0 && ra >= 0 && ca < nx && ra < ny &&
        texel_blocks(zr, nx, a, d, ca, ra, axis_span(a.y, d.y, (float)ra), w_s, delta, tol))
        return true;
    int r0 = max((int)floor(fmin(a.y, b.y) - 1e-4f), 0);
    int r1 = min((int)floor(fmax(a.y, b.y) + 1e-4f), ny - 1);
    for (int r = r0; r <= r1; ++r) {
        float2 ty = axis_span(a.y, d.y, (float)r);
        if (ty.x > ty.y) continue;
        float xa = a.x + d.x * ty.x, xb = a.x + d.x * ty.y;
        int c0 = max((int)floor(fmin(xa, xb) - 1e-4f), 0);
        int c1 = min((int)floor(fmax(xa, xb) + 1e-4f), nx - 1);
        for (int c = c0; c <= c1; ++c)
            if (texel_blocks(zr, nx, a, d, c, r, ty, w_s, delta, tol)) return true;
    }
    return false;
}

/* Occupancy of a slab as bits, one per texel: row j's texels i in word i / 32 of
 * occ[j * words ..], words = (nx + 31) / 32. Any occupied texel in [x0, x1] x [y0, y1]? */
inline bool box_any(__global const uint *occ, int words, int x0, int y0, int x1, int y1)
{
    int w0 = x0 >> 5, w1 = x1 >> 5;
    uint first = ~0u << (x0 & 31), last = ~0u >> (31 - (x1 & 31));
    for (int r = y0; r <= y1; ++r) {
        __global const uint *row = occ + r * words;
        for (int w = w0; w <= w1; ++w) {
            uint m = (w == w0 ? first : ~0u) & (w == w1 ? last : ~0u);
            if (row[w] & m) return true;
        }
    }
    return false;
}

/* The vector read of one ray for a W-block: slice s-1 (plane `prev`, at texel (0, 0)) at the
 * centre-based coordinates (bx - 0.5, gy) of the W lanes, gy already clamped to the rows. For
 * one ray b is an affine map of a with slope 1 - f (f = delta / w_s), so along a row the reads
 * walk the previous slice's rows almost one texel per texel: the integer offset k steps back
 * by one at most once within W texels while (W - 1) f < 1, and the W reads are three
 * unaligned vector loads per row, not W gathers. The two rows are blended first (fy is the
 * same for all lanes), then each lane between its two columns. Needs the loads inside the
 * padded rows (block_is_fast checks). */
inline vecw zoom_read(__global const float *prev, int stride, int i0, vecw bx, int jy, float fy)
{
    const vecw lane = (vecw)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    vecw gx = bx - 0.5f;
    int k = (int)floor(gx.s0) - i0;
    vecw fr = gx - ((float)(i0 + k) + lane);  /* in (-1, 1): < 0 where the offset stepped back */
    __global const float *q0 = prev + jy * stride + i0 + k;
    __global const float *q1 = q0 + stride;
    vecw m = mix(vload16(0, q0), vload16(0, q1), fy);
    vecw p = mix(vload16(0, q0 + 1), vload16(0, q1 + 1), fy);
    vecw n = mix(vload16(0, q0 - 1), vload16(0, q1 - 1), fy);
    return m + fr * select(p - m, m - n, fr < 0.0f);
}

/* Row and weight of a ray's vertical read: centre-based gy = by - 0.5 clamped to the rows. */
inline int zoom_row(float by, int ny, float *fy)
{
    float gy = clamp(by - 0.5f, 0.0f, (float)(ny - 1));
    int jy = min((int)gy, ny - 2);
    *fy = gy - (float)jy;
    return jy;
}

/* Whether W-block (v, j) of slice s can take the fast kernel: the bounding box of all its
 * rays' segments (from the slice's sample bounds `sb` = (min x, min y, max x, max y)) holds
 * no occupied texel of slab s (occupancy bits `occ_s`), and every ray's vector read stays
 * inside the padded rows. */
inline bool block_is_fast(__global const uint *occ_s, float4 sb, int i0, int j, int nx, int ny,
                          int stride, float f)
{
    if (f * (float)(W - 1) >= 0.999f) return false;
    float a0 = (float)i0 + 0.5f, a1 = (float)(i0 + W) - 0.5f, ay = (float)j + 0.5f;
    float b0 = a0 + (sb.x - a0) * f, b1 = a1 + (sb.z - a1) * f;  /* extreme landing x */
    float bl = a0 + (sb.z - a0) * f;                            /* lane 0's largest */
    if ((int)floor(b0 - 0.5f) - 1 < -PADX || (int)floor(bl - 0.5f) + W > stride - PADX - 1)
        return false;
    float y_lo = fmin(ay, ay + (sb.y - ay) * f), y_hi = fmax(ay, ay + (sb.w - ay) * f);
    int x0 = max((int)floor(fmin(a0, b0) - 1e-3f), 0), x1 = min((int)floor(fmax(a1, b1) + 1e-3f), nx - 1);
    int y0 = max((int)floor(y_lo - 1e-3f), 0), y1 = min((int)floor(y_hi + 1e-3f), ny - 1);
    return x0 > x1 || y0 > y1 || !box_any(occ_s, (nx + 31) / 32, x0, y0, x1, y1);
}

/* Store a W-block's result: lanes past the grid and the row's pads repeat its edge. */
inline void store_block(__global float *row, vecw out, int i0, int v, int nv, int last,
                        int stride)
{
    if (v == nv - 1) {
        float tmp[W];
        vstore16(out, 0, tmp);
        float edge = tmp[last];
        for (int l = last + 1; l < W; ++l) tmp[l] = edge;
        out = vload16(0, tmp);
        for (int x = i0 + W; x < stride - PADX; ++x) row[x] = edge;
    }
    if (v == 0) {
        float edge = out.s0;
        for (int x = -PADX; x < 0; ++x) row[x] = edge;
    }
    vstore16(out, 0, row + i0);
}

/* One slice s >= 1, W texels of a row per work-item (gid = v + nv*j, v the W-block), in two
 * halves over the same blocks: propagate_fast takes the blocks block_is_fast allows (most:
 * a slab is mostly empty), two per work-item, propagate_slow the others; each returns at once
 * on the rest. Keeping the per-lane code out of the fast half's ray loop lets PoCL compile
 * that loop to straight vector code (measured 2x faster than one loop with both paths).
 *
 * The light is split into `channels` equal parts, each with its own visibility channel;
 * texel centre a at depth w_s shoots `per_region` rays at points of each part,
 * samples[sample_offset ..] in texel units on the light's plane (depth 0), region-major.
 * A ray reaches slice s-1 at b = a + (sample - a) * delta / w_s; if it passes through an
 * occluder of slab s (segment_blocked) it carries 0, else slice s-1's visibility of the same
 * region at b (bilinear). Each channel: mean over its rays.
 *
 * In a fast block no ray can be blocked, and the rays of one region land within f times the
 * region's size of each other (0.2 texel for a 1 m light split in two at 256^2): there the
 * mean of their reads is taken as one read where the mean of their samples lands, `means`
 * (exact where slice s-1 is linear; that spread is well inside the bilinear read's own
 * blur). This is "rays through empty space only zoom and blur", a quarter of the reads at
 * 4 rays per region; measured against Cycles it changes nothing (bench/bench_slices.py). */
inline int propagate_fast(int gid, __global float *vis, __global const uint *occ,
                           __global const float2 *samples, __global const float2 *means,
                           __global const float4 *bounds,
                           int channels, int per_region, int sample_offset, int n, int s,
                           int nx, int ny, int stride, float w_s, float delta)
{
    /* Two W-blocks per work-item (v, v + 1), sharing each ray's setup and row reads. */
    int nv = (nx + W - 1) / W, np2 = (nv + 1) / 2;
    int v = 2 * (gid % np2), j = gid / np2;
    int i0 = v * W;
    float f = delta / w_s;
    __global const uint *occ_s = occ + (size_t)s * ny * ((nx + 31) / 32);
    float4 sb = bounds[n];
    bool fast_a = block_is_fast(occ_s, sb, i0, j, nx, ny, stride, f);
    bool fast_b = v + 1 < nv && block_is_fast(occ_s, sb, i0 + W, j, nx, ny, stride, f);
    int slow = (fast_a ? 0 : 1) | ((fast_b || v + 1 >= nv) ? 0 : 2);
    if (!fast_a && !fast_b) return slow;
    int plane = stride * ny;
    const vecw lane = (vecw)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    vecw ax = (vecw)((float)i0 + 0.5f) + lane, bx = ax + (float)W;
    float ay = (float)j + 0.5f;
    /* Only a fast block's reads are known to stay inside the padded rows: a block that is
     * not fast reads the other's range instead (discarded). */
    int i1 = fast_b ? i0 + W : i0;
    vecw ax1 = fast_b ? bx : ax;
    int ia = fast_a ? i0 : i1;
    vecw ax0 = fast_a ? ax : ax1;
    for (int c = 0; c < channels; ++c) {
        __global const float *prev = vis + (size_t)((s - 1) * channels + c) * plane + PADX;
        float2 y = means[n * channels + c];
        float fy;
        int jy = zoom_row(ay + (y.y - ay) * f, ny, &fy);
        vecw sa = zoom_read(prev, stride, ia, ax0 + ((vecw)(y.x) - ax0) * f, jy, fy);
        vecw sbv = zoom_read(prev, stride, i1, ax1 + ((vecw)(y.x) - ax1) * f, jy, fy);
        __global float *row = vis + (size_t)(s * channels + c) * plane + PADX + j * stride;
        if (fast_a)
            store_block(row, sa, i0, v, nv, min(nx - i0, W) - 1, stride);
        if (fast_b)
            store_block(row, sbv, i0 + W, v + 1, nv, min(nx - i0 - W, W) - 1, stride);
    }
    return slow;
}

inline void propagate_slow(int v, int j, __global float *vis, __global const float2 *zrange,
                           __global const uint *occ, __global const float2 *samples,
                           __global const float4 *bounds, int channels, int per_region,
                           int sample_offset, int n, int s, int nx, int ny, int stride,
                           float w_s, float delta)
{
    int nv = (nx + W - 1) / W;
    int i0 = v * W;
    float f = delta / w_s;
    __global const uint *occ_s = occ + (size_t)s * ny * ((nx + 31) / 32);
    int plane = stride * ny;
    int last = min(nx - i0, W) - 1;  /* last lane inside the grid */
    __global const float2 *zr = zrange + (size_t)s * nx * ny;
    float tol = DEPTH_TOL * delta;
    const vecw lane = (vecw)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    vecw ax = (vecw)((float)i0 + 0.5f) + lane;
    float ay = (float)j + 0.5f;
    /* A lane whose own texel holds surface at depth w_s (a floor on the slice plane, the
     * inside of a solid) has every ray blocked at its start; a lane with no occupied texel
     * in the box of all its rays (the slice's sample bounds) has none blocked. */
    float4 sb = bounds[n];
    int words = (nx + 31) / 32;
    float open[W];
    int any_open = 0, near = 0;
    for (int l = 0; l < W; ++l) {
        float2 z = (l <= last) ? zr[i0 + l + nx * j] : (float2)(EMPTY_Z, -EMPTY_Z);
        open[l] = (z.x <= w_s + tol && z.y >= w_s - tol) ? 0.0f : 1.0f;
        any_open |= open[l] > 0.0f;
        float a = (float)(i0 + l) + 0.5f;
        float u_lo = fmin(a, a + (sb.x - a) * f), u_hi = fmax(a, a + (sb.z - a) * f);
        float v_lo = fmin(ay, ay + (sb.y - ay) * f), v_hi = fmax(ay, ay + (sb.w - ay) * f);
        int u0 = max((int)floor(u_lo - 1e-3f), 0), u1 = min((int)floor(u_hi + 1e-3f), nx - 1);
        int v0 = max((int)floor(v_lo - 1e-3f), 0), v1 = min((int)floor(v_hi + 1e-3f), ny - 1);
        if (l <= last && open[l] > 0.0f && u0 <= u1 && v0 <= v1 &&
            box_any(occ_s, words, u0, v0, u1, v1))
            near |= 1 << l;
    }
    vecw open_v = vload16(0, open);
    bool vector_ok = f * (float)(W - 1) < 0.999f;
    for (int c = 0; c < channels; ++c) {
        __global const float *prev = vis + (size_t)((s - 1) * channels + c) * plane + PADX;
        vecw sum = (vecw)(0.0f);
        for (int r = 0; r < per_region && any_open; ++r) {
            float2 y = samples[sample_offset + c * per_region + r];
            float by = ay + (y.y - ay) * f;
            vecw bx = ax + ((vecw)(y.x) - ax) * f;
            int k = (int)floor(bx.s0 - 0.5f) - i0;
            vecw value;
            if (vector_ok && i0 + k - 1 >= -PADX && i0 + k + W <= stride - PADX - 1) {
                float fy;
                int jy = zoom_row(by, ny, &fy);
                value = zoom_read(prev, stride, i0, bx, jy, fy);
            } else {  /* long rays (slices next to the light) or far off the grid: per texel */
                float tmp[W];
                for (int l = 0; l < W; ++l) {
                    float a = (float)(i0 + l) + 0.5f;
                    tmp[l] = slice_bilinear(prev, stride, nx, ny,
                                            (float2)(a + (y.x - a) * f, by) - 0.5f);
                }
                value = vload16(0, tmp);
            }
            float keep[W];
            for (int l = 0; l < W; ++l) {
                keep[l] = 1.0f;
                if (!((near >> l) & 1)) continue;
                float2 a = (float2)((float)(i0 + l) + 0.5f, ay);
                if (segment_blocked(zr, nx, ny, a, a + (y - a) * f, w_s, delta)) keep[l] = 0.0f;
            }
            sum += value * vload16(0, keep);
        }
        store_block(vis + (size_t)(s * channels + c) * plane + PADX + j * stride,
                    sum * open_v * (1.0f / (float)per_region), i0, v, nv, last, stride);
    }
}

/* One launch per slice, a work-item per pair of W-blocks: propagate_fast does the fast ones,
 * then propagate_slow each of the others. */
__kernel void propagate(__global float *vis, __global const float2 *zrange,
                        __global const uint *occ, __global const float2 *samples,
                        __global const float2 *means,
                        __global const float4 *bounds, int channels, int per_region,
                        int sample_offset, int n, int s, int nx, int ny, int stride,
                        float w_s, float delta)
{
    int gid = get_global_id(0);
    int nv = (nx + W - 1) / W, np2 = (nv + 1) / 2;
    if (gid >= np2 * ny) return;
    int slow = propagate_fast(gid, vis, occ, samples, means, bounds, channels, per_region,
                              sample_offset, n, s, nx, ny, stride, w_s, delta);
    int v = 2 * (gid % np2), j = gid / np2;
    for (int h = 0; h < 2; ++h)
        if ((slow >> h) & 1)
            propagate_slow(v + h, j, vis, zrange, occ, samples, bounds, channels, per_region,
                           sample_offset, n, s, nx, ny, stride, w_s, delta);
}

/* Occupancy bits of every slab (see box_any): one work-item per (slab, row, word); only
 * slabs s % slab_stride == slab_phase. */
__kernel void occupancy(__global const float2 *zrange, int nx, int ny, int s_count,
                        int slab_stride, int slab_phase, __global uint *occ)
{
    int gid = get_global_id(0);
    int words = (nx + 31) / 32;
    if (gid >= s_count * ny * words) return;
    int w = gid % words, row = gid / words;  /* row = j + ny * s */
    if ((row / ny) % slab_stride != slab_phase) return;
    __global const float *z = (__global const float *)(zrange + (size_t)row * nx + 32 * w);
    uint bits = 0;
    if (32 * w + 32 <= nx) {  /* a whole word: 8 texels (16 floats) per vector compare */
        const int8 weight = (int8)(1, 2, 4, 8, 16, 32, 64, 128);
        for (int q = 0; q < 4; ++q) {
            float16 v = vload16(q, z);
            int8 m = (v.even <= v.odd) & weight;
            int4 h = m.lo + m.hi;
            int2 g = h.lo + h.hi;
            bits |= (uint)(g.x + g.y) << (8 * q);
        }
    } else {
        for (int b = 0; 32 * w + b < nx; ++b)
            bits |= (z[2 * b] <= z[2 * b + 1] ? 1u : 0u) << b;
    }
    occ[gid] = bits;
}

/* A float's bits as an unsigned key that orders like the float (negative ones included). */
inline uint ordered_bits(float x)
{
    uint u = as_uint(x);
    return (u & 0x80000000u) ? ~u : (u | 0x80000000u);
}

/* Rasteriser, pass 1 of 2: one work-item per (triangle, 8x8 tile of its bounding box).
 * tris: per triangle 3 float4 corners (u, v in texel units, w metres, facing: +1 toward the
 * light); boxes: per triangle its texel box (x0, y0, x1, y1), inclusive and clipped to the
 * grid; pairs: (triangle, tile index within its box, row-major over tiles_x tiles).
 *
 * Per texel the triangle is clipped to the texel's square (Sutherland-Hodgman, the square
 * widened by 1e-4 texel so triangles on a texel edge count on both sides); depth is linear
 * on it, so the clipped polygon's vertices give its exact depth range, edge-on triangles
 * (walls seen from the light) included. That range, split at the slice planes, goes into
 * each slab's (zmin, zmax) in zr, by int atomics on the float bits (depths are clipped to
 * [depths[0], depths[S-1]] >= 0, where int order is float order, and the caller fills zr
 * with (1e30, -1e30), whose bits order right too); a surface on a slice plane lands in the
 * slabs on both sides.
 * Only slabs k with k % slab_stride == slab_phase are written (a partial update refreshes
 * those; slab_stride 1: all).
 * The crossing of the texel centre's column (for inside/outside) is appended to the
 * column's list (at most MAX_CROSSINGS kept) as a key that orders like its depth, with the
 * lowest bit replaced by its facing (1: toward the light). */
__kernel void raster(__global const float4 *tris, __global const int4 *boxes,
                     __global const int2 *pairs, int pair_count, __global const float *depths,
                     int s_count, int nx, int ny, int slab_stride, int slab_phase,
                     __global int *zr, __global int *cross_count, __global uint *cross_key)
{
    int gid = get_global_id(0);
    if (gid >= pair_count) return;
    int2 pr = pairs[gid];
    int4 box = boxes[pr.x];
    int tiles_x = (box.z - box.x) / 8 + 1;
    int tx = pr.y % tiles_x, ty = pr.y / tiles_x;
    float4 A = tris[3 * pr.x], B = tris[3 * pr.x + 1], C = tris[3 * pr.x + 2];
    float w0 = depths[0], wl = depths[s_count - 1];
    float delta = depths[1] - depths[0];
    float area = (B.x - A.x) * (C.y - A.y) - (B.y - A.y) * (C.x - A.x);
    int plane = nx * ny;
    const float eps = 1e-4f;
    /* Triangles of some area in (u, v) (not edge-on): edge functions, normalised so that
     * inside is >= 0 and measured in texels, and the depth plane w = w0 + gu u + gv v. A
     * texel whose four corners are all inside takes its depth range from the plane at the
     * corners (the usual case: no clipping); one with all corners outside one edge is missed. */
    bool flat = fabs(area) > 1e-3f;
    float sgn = area < 0.0f ? -1.0f : 1.0f;
    float3 e[3];
    float2 pa[3] = {A.xy, B.xy, C.xy};
    for (int k = 0; k < 3; ++k) {
        float2 p = pa[k], q = pa[(k + 1) % 3];
        float2 nrm = sgn * (float2)(p.y - q.y, q.x - p.x);  /* inward normal of edge p -> q */
        float len = fmax(length(nrm), 1e-20f);
        e[k] = (float3)(nrm / len, -dot(nrm, p) / len);
    }
    float gu = ((B.z - A.z) * (C.y - A.y) - (C.z - A.z) * (B.y - A.y)) / (flat ? area : 1.0f);
    float gv = ((C.z - A.z) * (B.x - A.x) - (B.z - A.z) * (C.x - A.x)) / (flat ? area : 1.0f);
    float wc = A.z - gu * A.x - gv * A.y;
    for (int jj = box.y + 8 * ty; jj <= min(box.w, box.y + 8 * ty + 7); ++jj) {
        for (int ii = box.x + 8 * tx; ii <= min(box.z, box.x + 8 * tx + 7); ++ii) {
            float3 poly[8], tmp[8];
            int n = 0;
            bool clip = true;
            if (flat) {
                float lo_in = INFINITY, miss = 0.0f;
                for (int k = 0; k < 3; ++k) {
                    /* edge function at the square's corners: min and max over the 4 */
                    float base = e[k].x * ii + e[k].y * jj + e[k].z;
                    float c_min = base + fmin(e[k].x, 0.0f) + fmin(e[k].y, 0.0f);
                    float c_max = base + fmax(e[k].x, 0.0f) + fmax(e[k].y, 0.0f);
                    lo_in = fmin(lo_in, c_min);
                    miss = fmax(miss, (c_max < -eps) ? 1.0f : 0.0f);
                }
                if (miss > 0.0f) {
                    clip = false;  /* n = 0: nothing of the triangle in this texel */
                } else if (lo_in >= 0.0f) {
                    float w00 = wc + gu * ii + gv * jj;
                    float lo = w00 + fmin(gu, 0.0f) + fmin(gv, 0.0f);
                    float hi = w00 + fmax(gu, 0.0f) + fmax(gv, 0.0f);
                    poly[0] = (float3)(0.0f, 0.0f, lo);
                    poly[1] = (float3)(0.0f, 0.0f, hi);
                    n = 2;
                    clip = false;
                }
            }
            if (clip) {
            /* Clip against x >= ii - eps, x <= ii+1+eps, y >= jj - eps, y <= jj+1+eps. */
            poly[0] = A.xyz; poly[1] = B.xyz; poly[2] = C.xyz;
            n = 3;
            for (int side = 0; side < 4 && n > 0; ++side) {
                int m = 0;
                for (int e = 0; e < n; ++e) {
                    float3 p = poly[e], q = poly[(e + 1) % n];
                    float dp, dq;
                    if (side == 0) { dp = p.x - (ii - eps); dq = q.x - (ii - eps); }
                    else if (side == 1) { dp = (ii + 1 + eps) - p.x; dq = (ii + 1 + eps) - q.x; }
                    else if (side == 2) { dp = p.y - (jj - eps); dq = q.y - (jj - eps); }
                    else { dp = (jj + 1 + eps) - p.y; dq = (jj + 1 + eps) - q.y; }
                    if (dp >= 0.0f && m < 8) tmp[m++] = p;
                    if ((dp >= 0.0f) != (dq >= 0.0f) && m < 8)
                        tmp[m++] = p + (q - p) * (dp / (dp - dq));
                }
                n = min(m, 8);
                for (int e = 0; e < n; ++e) poly[e] = tmp[e];
            }
            }
            if (n > 0) {
                float lo = poly[0].z, hi = poly[0].z;
                for (int e = 1; e < n; ++e) { lo = fmin(lo, poly[e].z); hi = fmax(hi, poly[e].z); }
                lo = fmax(lo, w0); hi = fmin(hi, wl);
                if (lo <= hi) {
                    int ka = clamp((int)ceil((lo - w0) / delta - 1e-5f), 1, s_count - 1);
                    int kb = clamp((int)floor((hi - w0) / delta + 1e-5f) + 1, 1, s_count - 1);
                    if (slab_stride > 1)  /* partial update: only slabs k % stride == phase */
                        ka += (slab_phase - ka % slab_stride + slab_stride) % slab_stride;
                    for (int k = ka; k <= kb; k += slab_stride) {
                        float z0 = fmax(lo, depths[k - 1]), z1 = fmin(hi, depths[k]);
                        if (z0 <= z1) {
                            int idx = ii + nx * jj + plane * k;
                            atomic_min(&zr[2 * idx], as_int(z0));
                            atomic_max(&zr[2 * idx + 1], as_int(z1));
                        }
                    }
                }
            }
            /* The texel centre's column crossing. */
            if (fabs(area) > 1e-12f) {
                float cu = ii + 0.5f, cv = jj + 0.5f;
                float l1 = ((B.x - cu) * (C.y - cv) - (B.y - cv) * (C.x - cu)) / area;
                float l2 = ((C.x - cu) * (A.y - cv) - (C.y - cv) * (A.x - cu)) / area;
                float l3 = 1.0f - l1 - l2;
                if (l1 >= -1e-6f && l2 >= -1e-6f && l3 >= -1e-6f) {
                    float d = l1 * A.z + l2 * B.z + l3 * C.z;
                    int col = ii + nx * jj;
                    int slot = atomic_inc(&cross_count[col]);
                    if (slot < MAX_CROSSINGS)
                        cross_key[col * MAX_CROSSINGS + slot] =
                            (ordered_bits(d) & ~1u) | (A.w > 0.0f ? 1u : 0u);
                }
            }
        }
    }
}

/* Rasteriser, pass 2: per texel column, which slice planes lie inside a solid. A plane is
 * inside when the nearest crossing before it faces the light (an entry) and the nearest after
 * it faces away (an exit); unlike a winding count this stays right with open meshes in the
 * column. "Before slice s" means in bucket floor((d - w0) / delta) + 1 <= s, as the numpy
 * reference has it; on equal depths the entry counts as later. So with the crossings sorted,
 * the inside planes are, for each consecutive (entry, exit) pair, those from the entry's
 * bucket to before the exit's. A slab that starts or ends inside extends its interval to that
 * slice (zr holds floats here: pass 1 fills it with (EMPTY, -EMPTY), whose int bits order
 * right for the atomics). `inside` (zeroed by the caller) gets a 1 per inside plane if
 * write_inside. Cost is per crossing and per inside plane, not per slice. Slabs as in pass 1. */
inline int crossing_bucket(uint k, float w0, float delta, int s_count)
{
    uint u = (k & 0x80000000u) ? (k & 0x7fffffffu) : ~k;  /* undo ordered_bits */
    return clamp((int)floor((as_float(u) - w0) / delta) + 1, 0, s_count);
}

__kernel void raster_finish(__global float2 *zr, __global const int *cross_count,
                            __global uint *cross_key, __global const float *depths,
                            int s_count, int nx, int ny, int slab_stride, int slab_phase,
                            __global uchar *inside, int write_inside)
{
    int col = get_global_id(0);
    int plane = nx * ny;
    if (col >= plane) return;
    int count = min(cross_count[col], MAX_CROSSINGS);
    if (count < 2) return;
    __global uint *keys = cross_key + col * MAX_CROSSINGS;
    for (int a = 1; a < count; ++a) {  /* insertion sort: a handful of keys */
        uint k = keys[a];
        int b = a - 1;
        for (; b >= 0 && keys[b] > k; --b) keys[b + 1] = keys[b];
        keys[b + 1] = k;
    }
    float w0 = depths[0], delta = depths[1] - depths[0];
    for (int c = 0; c + 1 < count; ++c) {
        if (!(keys[c] & 1u) || (keys[c + 1] & 1u)) continue;
        int s1 = crossing_bucket(keys[c + 1], w0, delta, s_count);
        for (int s = crossing_bucket(keys[c], w0, delta, s_count); s < s1; ++s) {
            if (write_inside) inside[col + plane * s] = 1;
            if (s >= 1 && s % slab_stride == slab_phase)
                zr[col + plane * s].y = fmax(zr[col + plane * s].y, depths[s]);
            if (s + 1 < s_count && (s + 1) % slab_stride == slab_phase)
                zr[col + plane * (s + 1)].x = fmin(zr[col + plane * (s + 1)].x, depths[s]);
        }
    }
    if (slab_phase == 0) zr[col] = (float2)(EMPTY_Z, -EMPTY_Z);  /* slab 0 stays empty */
}

/* Trilinear read of the stack at coords[gid] = (centre-based texel x, y, slice index),
 * clamped to the stack (receivers are fitted inside it), summed over the light's regions
 * with the receiver's weights (weights[gid * regions + r]: the region's share of the light
 * the receiver gets; weighted = 0: equal shares); times coords[gid].w (its irradiance). */
/* blur > 0: average four lookups at (+-blur/2, +-blur/2) texels, a box filter of that width
 * on top of the bilinear one, which hides the texel steps of hard shadow edges. */
__kernel void lookup(__global const float *vis, __global const float4 *coords, int n, int nx,
                     int ny, int stride, int ns, int regions, float blur,
                     __global const float *weights, int weighted, __global float *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float4 c = coords[gid];
    float z = clamp(c.z, 0.0f, (float)(ns - 1));
    int s0 = min((int)z, ns - 1), s1 = min(s0 + 1, ns - 1);
    int plane = stride * ny;
    int taps = blur > 0.0f ? 4 : 1;
    float total = 0.0f;
    for (int t = 0; t < taps; ++t) {
        float2 xy = c.xy;
        if (taps > 1) xy += (float2)((t & 1) ? 0.5f : -0.5f, (t & 2) ? 0.5f : -0.5f) * blur;
        for (int r = 0; r < regions; ++r) {
            float a = slice_bilinear(vis + (size_t)(s0 * regions + r) * plane + PADX, stride, nx, ny, xy);
            float b = slice_bilinear(vis + (size_t)(s1 * regions + r) * plane + PADX, stride, nx, ny, xy);
            float w = weighted ? weights[(size_t)gid * regions + r] : 1.0f / (float)regions;
            total += w * mix(a, b, z - (float)s0);
        }
    }
    out[gid] = total / (float)taps * c.w;
}

/* Each receiver's share of the light from each region: Lambert's form factor of each region
 * polygon (polys: regions x k world corners, counter-clockwise about the light's normal;
 * k <= MAX_REGION_CORNERS), the polygon first clipped to the receiver's upper hemisphere
 * (Sutherland-Hodgman), then normalised over the regions (equal shares where the light
 * gives nothing). out: n x regions. As slices/area_light.py's polygon_form_factor, in float.
 * side > 0 (a rectangle split side x side, at most 4) allows the shared-edge path below. */
#define MAX_REGION_CORNERS 16
inline float edge_term(float3 a, float3 b, float3 N)
{
    float3 c = cross(a, b);
    float s = length(c);
    return s > 0.0f ? atan2(s, dot(a, b)) * dot(c, N) / s : 0.0f;
}

__kernel void region_shares(__global const float4 *points, __global const float4 *normals,
                            int n, __global const float4 *polys, int regions, int k,
                            __global const float4 *grid, int side, float orientation,
                            __global float *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float3 P = points[gid].xyz, N = normals[gid].xyz;
    float total = 0.0f;
    /* A rectangle's regions share their edges: with every corner of the (side + 1)^2 grid
     * above the horizon (no clipping), each edge's term is computed once, not twice. grid:
     * the corners, row-major over the light's second axis; orientation -1 where its axes
     * are mirrored about the normal. */
    int above = side > 0;
    for (int c = 0; above && c < (side + 1) * (side + 1); ++c)
        above = dot(grid[c].xyz - P, N) >= 0.0f;
    if (above && side <= 4) {
        float h[5][4], v[5][5];  /* h[j][i]: (i, j) -> (i + 1, j); v[j][i]: (i, j) -> (i, j + 1) */
        for (int j = 0; j <= side; ++j)
            for (int i = 0; i <= side; ++i) {
                float3 a = grid[j * (side + 1) + i].xyz - P;
                if (i < side) h[j][i] = edge_term(a, grid[j * (side + 1) + i + 1].xyz - P, N);
                if (j < side) v[j][i] = edge_term(a, grid[(j + 1) * (side + 1) + i].xyz - P, N);
            }
        for (int j = 0; j < side; ++j)
            for (int i = 0; i < side; ++i) {
                float sum = h[j][i] + v[j][i + 1] - h[j + 1][i] - v[j][i];
                float ff = fmax(-orientation * sum / (2.0f * M_PI_F), 0.0f);
                out[(size_t)gid * regions + j * side + i] = ff;
                total += ff;
            }
    } else {
        for (int g = 0; g < regions; ++g) {
            float3 clipped[2 * MAX_REGION_CORNERS];
            int m = 0;
            for (int i = 0; i < k; ++i) {
                float3 a = polys[g * k + i].xyz - P, b = polys[g * k + (i + 1) % k].xyz - P;
                float da = dot(a, N), db = dot(b, N);
                if (da >= 0.0f) clipped[m++] = a;
                if ((da >= 0.0f) != (db >= 0.0f)) clipped[m++] = a + (da / (da - db)) * (b - a);
            }
            float sum = 0.0f;
            for (int i = 0; i < m; ++i)
                sum += edge_term(clipped[i], clipped[(i + 1) % m], N);
            float ff = fmax(-sum / (2.0f * M_PI_F), 0.0f);
            out[(size_t)gid * regions + g] = ff;
            total += ff;
        }
    }
    for (int g = 0; g < regions; ++g) {
        size_t i = (size_t)gid * regions + g;
        out[i] = total > 0.0f ? out[i] / total : 1.0f / (float)regions;
    }
}
