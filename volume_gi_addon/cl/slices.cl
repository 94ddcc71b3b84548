/* Irradiance slices (technique 1 of the talk): visibility of a planar light carried from the
 * slice nearest the light outward, each ray traced only to the previous slice.
 *
 * Texel units: texel (i, j) covers [i, i+1] x [j, j+1], its centre is (i + 0.5, j + 0.5).
 * Slab s (1 <= s < S) lies between slices s-1 and s; zrange[s] holds per texel the
 * (min, max) light-space depth of the occluders in it, (1e30, -1e30) when empty (slab 0 always
 * is), index i + nx*(j + ny*s).
 *
 * Visibility is one bit per texel and light point: slice s has K bit planes (K points on the
 * light, region-major), each ny rows of words = ceil(nx / 32) uints; texel (i, j) of point k
 * is bit i % 32 of word vis[((s*K + k)*ny + j)*words + i/32]. A bit says whether that point
 * of the light is seen from the texel's centre on the slice. */
#include "common.h"
#include "bvh.h"

/* Built with -D from slices/stack.py (DEFINES): EMPTY_Z the zmin of an empty texel,
 * MAX_CROSSINGS surfaces kept per texel column for inside/outside, BAND rows of texels per
 * band bit of the occupancy. */
#define DEPTH_TOL 1e-3f /* of a slab: a ray ending on a slice plane meets what lies on it */

/* The part [t0, t1] of segment a + t d, t in [0, 1], between lo and hi along one axis
 * (texel columns or rows lo .. hi - 1); t0 > t1 when it misses. axis_span: one texel k. */
inline float2 rows_span(float a, float d, float lo, float hi)
{
    if (d == 0.0f)
        return (a >= lo && a <= hi) ? (float2)(0.0f, 1.0f) : (float2)(1.0f, 0.0f);
    float u = (lo - a) / d, v = (hi - a) / d;
    return (float2)(fmax(fmin(u, v), 0.0f), fmin(fmax(u, v), 1.0f));
}

inline float2 axis_span(float a, float d, float k) { return rows_span(a, d, k, k + 1.0f); }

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

/* Does segment a -> b (texel units; depth w_s at a, w_s - delta at b) pass through an
 * occluder of the slab? Every texel the segment touches that is occupied (occ_s, band_s,
 * proj_s: the slab's texel, band and column-and-row bits) is tested once, with the depth
 * interval the segment has inside it against the texel's [zmin, zmax]: exact for the
 * rasterised slabs, however long the segment. A segment whose columns or rows hold nothing
 * in the slab misses it at once; else bands of BAND rows are walked first, then the rows of
 * a band whose span holds an occupied texel, then the columns such a row spans, so a long
 * ray (the slices next to the light) crosses empty space a band at a time. Texels outside
 * the grid hold nothing. */
inline bool segment_blocked(__global const float2 *zr, __global const uint *occ_s,
                            __global const uint *band_s, __global const uint *proj_s, int nx,
                            int ny, float2 a, float2 b, float w_s, float delta)
{
    float2 d = b - a;
    float tol = DEPTH_TOL * delta;
    int words = (nx + 31) / 32;
    int r0 = max((int)floor(fmin(a.y, b.y) - 1e-4f), 0);
    int r1 = min((int)floor(fmax(a.y, b.y) + 1e-4f), ny - 1);
    /* No occupied texel in the segment's columns, or in its rows, anywhere in the slab: it
     * meets nothing (a long ray beside a wall that runs along the rows or the columns). */
    int cx0 = max((int)floor(fmin(a.x, b.x) - 1e-4f), 0);
    int cx1 = min((int)floor(fmax(a.x, b.x) + 1e-4f), nx - 1);
    if (cx0 > cx1 || r0 > r1 || !box_any(proj_s, words, cx0, 0, cx1, 0) ||
        !box_any(proj_s + words, (ny + 31) / 32, r0, 0, r1, 0))
        return false;
    int ca = (int)floor(a.x), ra = (int)floor(a.y);
    /* The texel the ray starts in first: in a slab full of surface (a floor on the slice
     * plane, the inside of a solid) that settles it at once. */
    if (ca >= 0 && ra >= 0 && ca < nx && ra < ny &&
        texel_blocks(zr, nx, a, d, ca, ra, axis_span(a.y, d.y, (float)ra), w_s, delta, tol))
        return true;
    for (int rb = r0 / BAND; rb <= r1 / BAND; ++rb) {
        int lo = max(r0, rb * BAND), hi = min(r1, rb * BAND + BAND - 1);
        float2 tb = rows_span(a.y, d.y, (float)lo, (float)(hi + 1));
        if (tb.x > tb.y) continue;
        float xa = a.x + d.x * tb.x, xb = a.x + d.x * tb.y;
        int c0 = max((int)floor(fmin(xa, xb) - 1e-4f), 0);
        int c1 = min((int)floor(fmax(xa, xb) + 1e-4f), nx - 1);
        if (c0 > c1 || !box_any(band_s, words, c0, rb, c1, rb)) continue;
        for (int r = lo; r <= hi; ++r) {
            float2 ty = axis_span(a.y, d.y, (float)r);
            if (ty.x > ty.y) continue;
            xa = a.x + d.x * ty.x;
            xb = a.x + d.x * ty.y;
            c0 = max((int)floor(fmin(xa, xb) - 1e-4f), 0);
            c1 = min((int)floor(fmax(xa, xb) + 1e-4f), nx - 1);
            if (c0 > c1 || !box_any(occ_s, words, c0, r, c1, r)) continue;
            for (int c = c0; c <= c1; ++c)
                if (texel_blocks(zr, nx, a, d, c, r, ty, w_s, delta, tol)) return true;
        }
    }
    return false;
}

/* The occupancy buffer (slices/raster.py occupancy_bits): S slabs of texel bits (ny rows of
 * words), then S of band bits (one row of words per BAND rows), then S of column and row
 * bits (words, then ceil(ny / 32)). Where slab s's band bits and its column-and-row bits
 * start. */
inline size_t band_bits_at(int s, int s_count, int ny, int words)
{
    return ((size_t)s_count * ny + (size_t)s * ((ny + BAND - 1) / BAND)) * words;
}

inline size_t projection_bits_at(int s, int s_count, int ny, int words)
{
    return band_bits_at(s_count, s_count, ny, words) + (size_t)s * (words + (ny + 31) / 32);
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

/* Per slab, its column bits (bit i: texel column i holds an occupied texel; words) and row
 * bits (bit j: row j does; ceil(ny / 32) words), stored after the band bits, (S, words +
 * ceil(ny / 32)); one work-item per slab. */
__kernel void occupancy_projections(__global uint *occ, int nx, int ny, int s_count,
                                    int slab_stride, int slab_phase)
{
    int s = get_global_id(0);
    if (s >= s_count || s % slab_stride != slab_phase) return;
    int words = (nx + 31) / 32, nb = (ny + BAND - 1) / BAND, rwords = (ny + 31) / 32;
    __global const uint *bands = occ + band_bits_at(s, s_count, ny, words);
    __global const uint *rows = occ + (size_t)s * ny * words;
    __global uint *proj = occ + projection_bits_at(s, s_count, ny, words);
    for (int w = 0; w < words; ++w) {
        uint bits = 0u;
        for (int b = 0; b < nb; ++b) bits |= bands[b * words + w];
        proj[w] = bits;
    }
    for (int q = 0; q < rwords; ++q) {
        uint bits = 0u;
        for (int r = 32 * q; r < min(32 * q + 32, ny); ++r) {
            uint any = 0u;
            for (int w = 0; w < words; ++w) any |= rows[r * words + w];
            bits |= (any ? 1u : 0u) << (r - 32 * q);
        }
        proj[words + q] = bits;
    }
}

/* Band bits of every slab: bit i of band b is set when texel column i holds an occupied
 * texel in rows b*BAND .. b*BAND + BAND-1; stored after the texel bits, (S, nb, words). */
__kernel void occupancy_bands(__global uint *occ, int nx, int ny, int s_count, int slab_stride,
                              int slab_phase)
{
    int gid = get_global_id(0);
    int words = (nx + 31) / 32, nb = (ny + BAND - 1) / BAND;
    if (gid >= s_count * nb * words) return;
    int w = gid % words, b = (gid / words) % nb, s = gid / (words * nb);
    if (s % slab_stride != slab_phase) return;
    __global const uint *rows = occ + ((size_t)s * ny + b * BAND) * words + w;
    uint bits = 0u;
    for (int r = 0; r < BAND && b * BAND + r < ny; ++r) bits |= rows[r * words];
    occ[band_bits_at(s, s_count, ny, words) + b * words + w] = bits;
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

/* Lanes lo..hi (inclusive, clipped to 0..31) set. */
inline uint lane_range(int lo, int hi)
{
    lo = max(lo, 0); hi = min(hi, 31);
    if (lo > hi) return 0u;
    uint upto = hi >= 31 ? ~0u : ((1u << (hi + 1)) - 1u);
    return upto & (~0u << lo);
}

/* Bits base .. base + 31 of a plane row of `words` words as one word (bit l: texel base + l);
 * 0 <= base < 32 * words. Bits past the row's last word read 0, those past nx in its last
 * word whatever they hold: callers mask them off. */
inline uint row_bits(__global const uint *row, int base, int words)
{
    int q = base >> 5, r = base & 31;
    uint lo = row[q];
    if (r == 0) return lo;
    uint hi = q + 1 < words ? row[q + 1] : 0u;
    return (lo >> r) | (hi << (32 - r));
}

/* Last lane whose landing offset is at least o (see propagate): floor((A - o) / f). */
inline int last_lane(float A, float f, int o)
{
    return (int)clamp(floor((A - (float)o) / f), -1.0f, 32.0f);
}

/* The box (x0, y0, x1, y1) of every ray of the word's lanes from their texel centres a0 ..
 * a1 (row centre ay) to fraction g of the way to the light's points (bounds sb). */
inline int4 rays_box(float a0, float a1, float ay, float4 sb, float g, int nx, int ny)
{
    float bx0 = fmin(fmin(a0, a0 + (sb.x - a0) * g), fmin(a1, a1 + (sb.x - a1) * g));
    float bx1 = fmax(fmax(a0, a0 + (sb.z - a0) * g), fmax(a1, a1 + (sb.z - a1) * g));
    float by0 = fmin(ay, ay + (sb.y - ay) * g), by1 = fmax(ay, ay + (sb.w - ay) * g);
    return (int4)(max((int)floor(bx0 - 1e-3f), 0), max((int)floor(by0 - 1e-3f), 0),
                  min((int)floor(bx1 + 1e-3f), nx - 1), min((int)floor(by1 + 1e-3f), ny - 1));
}

/* Does box b (of rays_box) hold an occupied column of a band (band_s: a slab's band bits)? */
inline bool box_in_bands(__global const uint *band_s, int words, int4 b)
{
    return b.x <= b.z && b.y <= b.w && box_any(band_s, words, b.x, b.y / BAND, b.z, b.w / BAND);
}

/* One slice s >= 1: a work-item per 32-texel word of a row (gid = w + words * j), for every
 * light point k (samples[k], texel units on the light's plane, depth 0).
 *
 * The ray from texel centre a at depth w_s toward point k reaches slice s-1 at
 * b = a + (y_k - a) f, f = delta / w_s. If it passes through an occluder of slab s
 * (segment_blocked) its bit is 0, else the bit of point k at b on slice s-1: a texel next to
 * b, the one below or above it in each axis at random in proportion to its linear weight
 * (floor(b - 0.5 + 1 - xi), xi from a hash of word, point and slice: fixed, so no flicker,
 * and unbiased: a texel's bit is visibility sampled along the ray). Rounding to the nearest
 * texel would hold every ray that moves less than half a texel per slab in its own column,
 * as if the light were straight above; bilinear weights would need a number per point.
 * A texel whose slice point lies inside an occluder (its slab's depth interval holds w_s) is
 * 0 for every point.
 *
 * Along a word lane l reads texel floor(A + l (1 - f)) for point k, A = a_0 + (y_k - a_0) f
 * - 0.5 + 1 - xi (one xi for the word), that is l + o_l with o_l = floor(A - l f) falling
 * from floor(A): each offset holds for a run of lanes, read as one shifted word (row_bits):
 * a word costs a few operations per point, not 32 reads. Only lanes whose rays' box holds an occupied texel of
 * the slab (the band bits, then the texel bits) walk their segments. The slices' depths are
 * evenly spaced (depths[s], delta = depths[1] - depths[0]). */
__kernel void propagate(__global uint *vis, __global const float2 *zrange,
                        __global const uint *occ, __global const float2 *samples, float4 sb,
                        int points, int s, __global const float *depths, int s_count, int nx,
                        int ny)
{
    int gid = get_global_id(0);
    int words = (nx + 31) / 32;
    if (gid >= words * ny) return;
    int w = gid % words, j = gid / words;
    float w_s = depths[s], delta = depths[1] - depths[0];
    float f = delta / w_s;
    size_t plane = (size_t)words * ny;
    __global const float2 *zr = zrange + (size_t)s * nx * ny;
    __global const uint *occ_s = occ + (size_t)s * ny * words;
    __global const uint *band_s = occ + band_bits_at(s, s_count, ny, words);
    __global const uint *proj_s = occ + projection_bits_at(s, s_count, ny, words);
    float tol = DEPTH_TOL * delta;
    int lanes = min(nx - 32 * w, 32);
    float ay = (float)j + 0.5f;
    /* Open lanes (slice point outside every occluder), and near ones: an occupied texel in
     * the box of all their rays' segments (sb: the points' bounds). */
    uint open = 0u, near = 0u;
    float a0 = (float)(32 * w) + 0.5f, a1 = a0 + (float)(lanes - 1);
    bool any_near = box_in_bands(band_s, words, rays_box(a0, a1, ay, sb, f, nx, ny));
    for (int l = 0; l < lanes; ++l) {
        float2 z = zr[32 * w + l + nx * j];
        if (z.x <= w_s + tol && z.y >= w_s - tol) continue;
        open |= 1u << l;
        if (!any_near) continue;
        float a = (float)(32 * w + l) + 0.5f;
        int4 mine = rays_box(a, a, ay, sb, f, nx, ny);
        if (box_in_bands(band_s, words, mine) &&
            box_any(occ_s, words, mine.x, mine.y, mine.z, mine.w))
            near |= 1u << l;
    }
    __global uint *out = vis + (size_t)s * points * plane + j * words + w;
    __global const uint *prev = vis + (size_t)(s - 1) * points * plane;
    for (int k = 0; k < points; ++k) {
        uint bits = 0u;
        if (open) {
            float2 y = samples[k];
            /* One draw for rows j and ny-1-j, the row's flipped: a light mirrored with the
             * scene keeps its u and turns its v over (rows run the other way), and the bake
             * stays the same to rounding. */
            uint cell = (uint)w + (uint)words * ((uint)min(j, ny - 1 - j) +
                                                 (uint)ny * ((uint)k + (uint)points * (uint)s));
            uint h = mix_bits(cell * 747796405u + 2891336453u);
            float xi_x = (float)(h & 0xffffu) * (1.0f / 65536.0f);
            float xi_y = (float)(h >> 16) * (1.0f / 65536.0f);
            if (j > ny - 1 - j) xi_y = 1.0f - xi_y;
            float A = a0 + (y.x - a0) * f - 0.5f + (1.0f - xi_x);
            float gy = clamp(ay + (y.y - ay) * f - 0.5f, 0.0f, (float)(ny - 1));
            int jy = min((int)gy + (xi_y < gy - floor(gy) ? 1 : 0), ny - 1);
            __global const uint *row = prev + (size_t)k * plane + jy * words;
            int o0 = (int)floor(A), o1 = (int)floor(A - (float)(lanes - 1) * f);
            for (int o = o0; o >= o1; --o) {
                int lo = o == o0 ? 0 : last_lane(A, f, o + 1) + 1;
                int hi = o == o1 ? lanes - 1 : last_lane(A, f, o);
                uint m = lane_range(lo, hi);
                if (!m) continue;
                if (o + lo >= 0 && o + hi <= nx - 1) {
                    bits |= row_bits(row, o + lo, words) << lo & m;
                } else {  /* past the grid's edge: its edge texel */
                    for (int l = max(lo, 0); l <= min(hi, 31); ++l) {
                        int t = clamp(o + l, 0, nx - 1);
                        bits |= ((row[t >> 5] >> (t & 31)) & 1u) << l;
                    }
                }
            }
            for (uint todo = near & bits; todo; todo &= todo - 1) {
                int l = 31 - clz(todo & -todo);
                float2 a = (float2)((float)(32 * w + l) + 0.5f, ay);
                if (segment_blocked(zr, occ_s, band_s, proj_s, nx, ny, a, a + (y - a) * f, w_s,
                                    delta))
                    bits &= ~(1u << l);
            }
        }
        out[(size_t)k * plane] = bits & open;
    }
}

/* The weights one axis of a lookup gives the texels base .. base + span - 1 (span <= SPAN):
 * the mean of the linear weights of taps at g - blur/2 and g + blur/2 (one tap at g when
 * blur is 0), each clamped to the n texels. */
#define SPAN 17 /* texels an axis can touch: settings.MAX_SHADOW_FILTER + 2, and one for
                 * g + blur/2 rounding up across a power of two */
inline int axis_weights(float g, float blur, int n, float *wt, int *span)
{
    int taps = blur > 0.0f ? 2 : 1;
    float lo_g = clamp(g - 0.5f * blur * (float)(taps - 1), 0.0f, (float)(n - 1));
    int base = min((int)lo_g, n - 1);
    *span = 0;
    for (int k = 0; k < SPAN; ++k) wt[k] = 0.0f;
    for (int t = 0; t < taps; ++t) {
        float x = clamp(g + (t ? 0.5f : -0.5f) * blur * (float)(taps - 1), 0.0f, (float)(n - 1));
        int i0 = min((int)x, n - 1), i1 = min(i0 + 1, n - 1);
        float fr = x - (float)i0;
        wt[min(i0 - base, SPAN - 1)] += (1.0f - fr) / (float)taps;
        wt[min(i1 - base, SPAN - 1)] += fr / (float)taps;
        *span = min(max(*span, i1 - base + 1), SPAN);
    }
    return base;
}

/* Each receiver's record of its sides (cl/bvh.h; flag 0): its own faces are the triangles
 * of the BVH's leaves within `touch` of P that P is a corner of and that face its way
 * (N . n > OWN_FACING), as the sky's covered() finds them. */
__kernel void receiver_sides(__global const float4 *points, __global const float4 *normals,
                             int n, __global const float4 *nodes, __global const float4 *frames,
                             float touch, __global float4 *out)
{
    int r = get_global_id(0);
    if (r >= n) return;
    float3 p = points[r].xyz, d = normals[r].xyz;
    float3 T, B, side[SIDES];
    frame_of(d, &T, &B);
    sides_clear(side);
    BvhWalk walk = {{0}, 1};
    for (int k; (k = bvh_next_overlap(&walk, p - touch, p + touch, nodes)) >= 0;) {
        __global const float4 *f = frames + 4 * k;
        float3 a = f[0].xyz, e1 = f[1].xyz, e2 = f[2].xyz;
        if (dot(d, f[3].xyz) > OWN_FACING && corner_distance2(p - a, e1, e2) <= touch * touch)
            sides_add(side, toward_face(p, d, a, e1, e2), T, B);
    }
    sides_store(out + r * (1 + SIDES), side, 0.0f);
}

/* Shirley's concentric map of p in [-1, 1]^2 onto the unit disk (slices/sampling.py's
 * concentric). */
inline float2 concentric(float2 p)
{
    if (fabs(p.x) > fabs(p.y)) {
        float phi = M_PI_4_F * p.y / p.x;
        return p.x * (float2)(cos(phi), sin(phi));
    }
    float phi = p.y == 0.0f ? M_PI_2_F : M_PI_2_F - M_PI_4_F * p.x / p.y;
    return p.y * (float2)(cos(phi), sin(phi));
}

/* A light point as one receiver aims at it (the traced model): c, the point in the units of
 * a cells x cells split of the light's parameter square (its cell floor(c), which holds
 * only its own region's points), moved by `shift` (fractions of a cell) with wraparound
 * within that cell, so that each receiver's points are its own stratified set and every
 * region keeps its count; then mapped onto the light as slices/sampling.py's light_points
 * does: p = 2 u - 1 (disks through the concentric map), light-space (u, v) = p.x axes.xy +
 * p.y axes.zw. Neighbouring receivers' shadow edges then step at different places, noise
 * rather than the same K-step staircase on every receiver. */
inline float2 light_point(float2 c, float2 shift, float cells, float4 axes, int disk)
{
    float2 cell = floor(c), w = c - cell + shift;
    float2 p = 2.0f * (cell + (w - floor(w))) / cells - 1.0f;
    if (disk) p = concentric(p);
    return p.x * axes.xy + p.y * axes.zw;
}

/* Receiver gid's share of the light from region r: its weight, or 1 / regions for all. */
inline float region_weight(__global const float *weights, int weighted, int gid, int regions,
                           int r)
{
    return weighted ? weights[(size_t)gid * regions + r] : 1.0f / (float)regions;
}

/* The traced lookup's shortcut (docs/design.md, Traced model): whether some triangle may
 * block a way from receiver P to the light, tested once for all its ways. Every way runs
 * inside the pyramid from P to the light's parallelogram `corners` (world, in order round
 * it; a disk's circumscribed one), grown by `margin` (the ways start that close to P); a
 * box or triangle wholly outside one of its planes by more than the margin, or wholly within
 * `flat` above P's tangent plane (N), which every way leaves at once, blocks none. False
 * when nothing may block: then every way is clear. Own faces are tested as any other (at a
 * crease they may block). */
inline bool outside_plane(float4 plane, float3 lo, float3 hi)
{
    return dot(plane.xyz, select(lo, hi, plane.xyz > 0.0f)) < plane.w;
}

inline bool pyramid_may_block(float3 P, float3 N, const float3 *corners, float margin,
                              float flat, __global const float4 *nodes,
                              __global const float4 *frames)
{
    /* Planes (n, w): the region lies where dot(n, x) >= w; a body with dot(n, x) < w at
     * every point is outside. Four sides through P and each edge, the light's plane, P's
     * tangent plane raised by `flat`. */
    float4 plane[6];
    float3 mid = 0.25f * (corners[0] + corners[1] + corners[2] + corners[3]);
    for (int i = 0; i < 4; ++i) {
        float3 n = cross(corners[i] - P, corners[(i + 1) & 3] - P);
        float len = length(n);
        if (!(len > 0.0f)) return true;
        n = dot(n, mid - P) >= 0.0f ? n / len : -n / len;
        plane[i] = (float4)(n, dot(n, P) - margin);
    }
    float3 cap = normalize(cross(corners[1] - corners[0], corners[3] - corners[0]));
    cap = dot(cap, P - mid) >= 0.0f ? cap : -cap;
    plane[4] = (float4)(cap, dot(cap, mid) - margin);
    plane[5] = (float4)(N, dot(N, P) + flat);
    int stack[BVH_STACK];
    int top = 0, node = 0;
    while (true) {
        __global const float4 *nd = nodes + 4 * node;
        int next[2], count = 0;
        for (int side = 0; side < 2; ++side) {
            int child = as_int(nd[2 * side].w);
            bool out = false;
            for (int j = 0; j < 6 && !out; ++j)
                out = outside_plane(plane[j], nd[2 * side].xyz, nd[2 * side + 1].xyz);
            if (out) continue;
            if (child >= 0) { next[count++] = child; continue; }
            __global const float4 *f = frames + 4 * ~child;
            float3 a = f[0].xyz, b = a + f[1].xyz, c = a + f[2].xyz;
            for (int j = 0; j < 6 && !out; ++j)
                out = dot(plane[j].xyz, a) < plane[j].w && dot(plane[j].xyz, b) < plane[j].w &&
                      dot(plane[j].xyz, c) < plane[j].w;
            if (!out) return true;
        }
        if (count == 2) {
            stack[top++] = next[1];
            node = next[0];
        } else if (count == 1) {
            node = next[0];
        } else {
            if (top == 0) return false;
            node = stack[--top];
        }
    }
}

/* Each receiver's visibility of the light (docs/design.md, Irradiance slices: the near
 * field): per light point k, the straight way from the receiver toward k is traced exactly
 * through the triangles (the BVH nodes/frames, cl/bvh.h) as far as the read slice, and the
 * stack's bit of point k is read where it gets there; the slices carry the rest of the way.
 *
 * The receiver P (world, at[gid].xyz; its normal up[gid].xyz) reads from Q = P + hop N, clear
 * of its own surface's texels; the read slice s_r is the last one at least `near` slice
 * spacings nearer the light than Q (none, or ns = 0, no stack at all: the way is traced
 * exactly all the way to the light; the traced model).
 * Point k's way leaves Q toward k, y_k = samples[k] on the light's plane, and meets slice
 * s_r at B_k; the segment P .. B_k is traced (hits within `touch` metres of P, or on faces
 * P is a corner of, are its own surface; it starts `into` metres into P's sides in turn
 * and as far off its surface, ray_start of its record faces[gid]), and if clear the bit
 * of k is read at B_k:
 * bilinear, or with blur > 0 box-filtered over that many texels on top (each texel the
 * filter touches read once, with the sum of its weights). A point below P's horizon gives
 * nothing whether seen or not (counted, it read a wall's face under a light the wall splits
 * 40 % dark where the light inside the wall is hidden): a region's share is the mean over
 * its points above the horizon (one with none above: over all its points; region r is
 * points starts[r] .. starts[r+1]-1), summed over the regions with the receiver's weights
 * (weights[gid * regions + r], its share of the light from each region; weighted = 0:
 * equal), times scale[gid] (its unoccluded irradiance).
 *
 * frame: the light's centre and axes u, v, n (world; light space (u, v, w) metres, w along
 * n); grid: (origin u, origin v, texel, depth of slice 0), all metres; delta: the slices'
 * spacing, metres.
 *
 * With cells > 0 (the traced model, no stack) samples[k] is point k in the units of a
 * cells x cells split of the light's parameter square, and every receiver moves the points
 * its own way within their cells (light_point): ids[gid] is the receiver's index. */
__kernel void lookup(__global const uint *vis, int nx, int ny, int ns,
                     __global const float4 *at, __global const float4 *up, int n,
                     __global const float *scale, __global const int *starts,
                     __global const float2 *samples, int regions, float4 centre, float4 axis_u,
                     float4 axis_v, float4 axis_n, float4 grid, float delta, float hop,
                     float near, float blur, __global const float4 *nodes,
                     __global const float4 *frames, float touch,
                     __global const float4 *faces, float into,
                     __global const float *weights, int weighted,
                     __global const int *ids, int cells, float4 light_axes, int disk,
                     __global float *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float irradiance = scale[gid];
    if (!(irradiance > 0.0f)) { out[gid] = 0.0f; return; }
    float3 P = at[gid].xyz, N = up[gid].xyz, C = centre.xyz;
    float3 U = axis_u.xyz, V = axis_v.xyz, W = axis_n.xyz;
    float3 Q = P + hop * N;
    float3 q = (float3)(dot(Q - C, U), dot(Q - C, V), dot(Q - C, W));
    float3 p = (float3)(dot(P - C, U), dot(P - C, V), dot(P - C, W));
    float3 nl = (float3)(dot(N, U), dot(N, V), dot(N, W));
    float texel = grid.z;
    int s_r = ns > 0 ? min((int)floor((q.z - grid.w) / delta - near), ns - 1) : -1;
    float w_r = s_r >= 0 ? grid.w + (float)s_r * delta : 0.0f;
    float f = s_r >= 0 && q.z > 0.0f ? clamp((q.z - w_r) / q.z, 0.0f, 1.0f) : 1.0f;
    int words = (nx + 31) / 32, points = starts[regions];
    size_t plane = (size_t)words * ny;
    __global const uint *slice = vis + (size_t)max(s_r, 0) * points * plane;
    float total = 0.0f;
    if (cells > 0) {  /* the traced model: with nothing in the way every way is clear */
        float3 A0 = light_axes.x * U + light_axes.y * V, A1 = light_axes.z * U + light_axes.w * V;
        float3 corner[4] = {C - A0 - A1, C + A0 - A1, C + A0 + A1, C - A0 + A1};
        float margin = 2.0f * into + touch;  /* the ways' starts lie within 1.5 into of P */
        bool above = true;
        for (int i = 0; i < 4; ++i)
            above = above && dot(corner[i] - P, N) > 2.0f * margin;
        if (above && !pyramid_may_block(P, N, corner, margin, 0.5f * into, nodes, frames)) {
            for (int r = 0; r < regions; ++r)
                total += region_weight(weights, weighted, gid, regions, r);
            out[gid] = total * irradiance;
            return;
        }
    }
    int last = -1;  /* the triangle that blocked the last way (bvh_ray_blocked_after) */
    uint h = cells > 0 ? receiver_hash(ids[gid]) : 0u;
    float2 shift = (float2)((float)(h & 65535u), (float)(h >> 16)) * (1.0f / 65536.0f);
#define POINT_K(k) (cells > 0 ? light_point(samples[k], shift, (float)cells, light_axes, disk) \
                              : samples[k] * texel + grid.xy)
    for (int r = 0; r < regions; ++r) {
        int k0 = starts[r], k1 = starts[r + 1];
        if (k0 == k1) { k0 = 0; k1 = points; }
        int above = 0;
        for (int k = k0; k < k1; ++k) {
            float2 y = POINT_K(k);
            above += dot((float3)(y, 0.0f) - p, nl) > 0.0f;
        }
        float seen = 0.0f;
        for (int k = k0; k < k1; ++k) {
            float2 y = POINT_K(k);
            if (above && !(dot((float3)(y, 0.0f) - p, nl) > 0.0f)) continue;
            float3 b = q + ((float3)(y, 0.0f) - q) * f;  /* light space, on slice s_r */
            float3 Bw = C + b.x * U + b.y * V + b.z * W;
            float3 S = ray_start(P, N, faces + (size_t)gid * (1 + SIDES), k, 0.0f, into);
            float3 seg = Bw - S;
            float len = length(seg);
            if (len > touch && bvh_ray_blocked_after(S, seg / len, touch, len, nodes, frames,
                                                     &last))
                continue;
            if (s_r < 0) { seen += 1.0f; continue; }  /* traced all the way to the light */
            float wx[SPAN], wy[SPAN];
            int span_x, span_y;
            int bx = axis_weights((b.x - grid.x) / texel - 0.5f, blur, nx, wx, &span_x);
            int by = axis_weights((b.y - grid.y) / texel - 0.5f, blur, ny, wy, &span_y);
            __global const uint *pk = slice + (size_t)k * plane;
            float v = 0.0f;
            for (int iy = 0; iy < span_y; ++iy) {
                __global const uint *row = pk + (by + iy) * words;
                float sx = 0.0f;
                for (int ix = 0; ix < span_x; ++ix) {
                    int tx = bx + ix;
                    sx += wx[ix] * (float)((row[tx >> 5] >> (tx & 31)) & 1u);
                }
                v += wy[iy] * sx;
            }
            seen += v;
        }
        float share = seen / (float)(above ? above : k1 - k0);
        total += region_weight(weights, weighted, gid, regions, r) * share;
    }
#undef POINT_K
    out[gid] = total * irradiance;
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

/* Lambert's form factor at P (unit normal N) of the polygon of k world corners `poly`
 * (counter-clockwise about the light's normal, k <= MAX_REGION_CORNERS), first clipped to
 * P's upper hemisphere (Sutherland-Hodgman). */
inline float clipped_form_factor(float3 P, float3 N, __global const float4 *poly, int k)
{
    float3 clipped[2 * MAX_REGION_CORNERS];
    int m = 0;
    for (int i = 0; i < k; ++i) {
        float3 a = poly[i].xyz - P, b = poly[(i + 1) % k].xyz - P;
        float da = dot(a, N), db = dot(b, N);
        if (da >= 0.0f) clipped[m++] = a;
        if ((da >= 0.0f) != (db >= 0.0f)) clipped[m++] = a + (da / (da - db)) * (b - a);
    }
    float sum = 0.0f;
    for (int i = 0; i < m; ++i)
        sum += edge_term(clipped[i], clipped[(i + 1) % m], N);
    return fmax(-sum / (2.0f * M_PI_F), 0.0f);
}

/* The light's unoccluded irradiance at each receiver: its polygon's clipped form factor
 * times `radiance`, 0 behind the light's plane (through `centre` with normal `axis_n`). As
 * slices/area_light.py's rect_irradiance, in float. */
__kernel void light_irradiance(__global const float4 *points, __global const float4 *normals,
                               int n, __global const float4 *poly, int k, float4 centre,
                               float4 axis_n, float radiance, __global float *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float3 P = points[gid].xyz;
    out[gid] = dot(P - centre.xyz, axis_n.xyz) > 0.0f
        ? radiance * clipped_form_factor(P, normals[gid].xyz, poly, k) : 0.0f;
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
            float ff = clipped_form_factor(P, N, polys + g * k, k);
            out[(size_t)gid * regions + g] = ff;
            total += ff;
        }
    }
    for (int g = 0; g < regions; ++g) {
        size_t i = (size_t)gid * regions + g;
        out[i] = total > 0.0f ? out[i] / total : 1.0f / (float)regions;
    }
}

