/* View-aligned irradiance volume (technique 3 of the talk). Units and the derivation of the
 * stored field and the shading formulas: docs/design.md, View-aligned irradiance volume.
 *
 * The volume is nz slices of nx*ny voxels, x-fastest: index = i + nx*(j + ny*k). Voxel (i,j,k)
 * sits on the view ray through pixel centre (i+0.5, j+0.5) at depth z_k = 1/w_k, where
 * w_k = w_near + k*dw (evenly spaced in 1/z, slice 0 at the near plane). Everything here is
 * in camera space: the camera at the origin looking down -Z, +Y up; depth z = -Z.
 *
 * A light is 4 float4s (see pack_lights in viewvol/lights.py):
 *   p0 = (position xyz, 1/R^2)          R = cut-off radius, metres
 *   p1 = (avg intensity r, g, b, mean)  average irradiance at 1 m (bake units * m^2)
 *   p2 = (emission axis xyz, cos_half)  spot: cosine of half the cone; others NO_CONE
 *   p3 = (inv_spread, lobe, r_min^2, 1/Rn^2) spot blend 1/((1-cos_half)*blend); lobe 1 =
 *                                       area light's cosine lobe; r_min = the light's radius
 *                                       floor; Rn = near radius (viewvol/near.py), the near
 *                                       field's window (1 - qn^2)^2, qn = r^2 / Rn^2
 */
#include "common.h"

/* Built with -D from viewvol/__init__.py (DEFINES): TILE the edge in voxels of a screen tile,
 * one slice of which is a bin of lights (viewvol/binning.py); NO_CONE the cos_half of a light
 * without a cone, below every cosine. */
#if TILE != 8
#error "splat computes a row of a tile as one float8: TILE must be 8"
#endif

inline float smooth01(float x)
{
    float t = clamp(x, 0.0f, 1.0f);
    return t * t * (3.0f - 2.0f * t);
}

/* The emission factor of a light toward direction d/|d| (d from the light, inv_r = 1/|d|):
 * 1 for a point light, Cycles' smoothstep cone for a spot, max(0, cos) for an area light. */
inline float emission(float3 d, float inv_r, float4 p2, float4 p3)
{
    float c = dot(d, p2.xyz) * inv_r;
    return smooth01((c - p2.w) * p3.x) * (1.0f - p3.y + p3.y * fmax(c, 0.0f));
}

/* Trilinear read at continuous voxel coordinates f (voxel centres at integers), clamped to
 * the volume (edge voxels extend half a voxel past the outermost centres). */
inline float8 sample_volume(__global const float8 *vol, int4 dims, float3 f)
{
    float3 hi = convert_float3(dims.xyz - 1);
    f = clamp(f, (float3)(0.0f), hi);
    int3 i0 = min(convert_int3(f), dims.xyz - 1);
    int3 i1 = min(i0 + 1, dims.xyz - 1);
    float3 t = f - convert_float3(i0);
    int sy = dims.x, sz = dims.x * dims.y;
    int b = i0.x + sy * i0.y + sz * i0.z;
    int dx = i1.x - i0.x, dy = (i1.y - i0.y) * sy, dz = (i1.z - i0.z) * sz;
    float8 c00 = mix(vol[b], vol[b + dx], t.x);
    float8 c10 = mix(vol[b + dy], vol[b + dy + dx], t.x);
    float8 c01 = mix(vol[b + dz], vol[b + dz + dx], t.x);
    float8 c11 = mix(vol[b + dz + dy], vol[b + dz + dy + dx], t.x);
    return mix(mix(c00, c10, t.y), mix(c01, c11, t.y), t.z);
}

/* A world point (w = 1) or direction (w = 0) in camera space: view = rows 0..2 of the
 * world->camera matrix (rigid). */
inline float3 to_camera(float4 view0, float4 view1, float4 view2, float3 x, float w)
{
    float4 h = (float4)(x, w);
    return (float3)(dot(view0, h), dot(view1, h), dot(view2, h));
}

/* The irradiance light L (a record) gives a surface with unit normal N at d = P - L's
 * position, unshadowed: 4 x its average irradiance there (a facing surface's) times the
 * cosine, r clamped at the light's radius floor. */
inline float3 light_irradiance(float3 d, float3 N, __global const float4 *L)
{
    float inv_r = rsqrt(fmax(dot(d, d), L[3].z));
    float cosn = fmax(-dot(N, d) * inv_r, 0.0f);
    return (4.0f * cosn * emission(d, inv_r, L[2], L[3]) * inv_r * inv_r) * L[1].xyz;
}

/* Splat by gather: each voxel sums the lights binned (on the host) to its tile of one
 * slice. Scatter-per-light would need float atomics, which PoCL's CPU device emulates with
 * compare-and-swap loops, or a pass per light; gather writes each voxel once and its cost is
 * bounded by the bin's list length, which the cut-off radius keeps short.
 * Each light adds, per voxel, a = window * emission / max(r, r_min)^2 with the window
 * (1 - q^2)^2 - (1 - qn^2)^2, q = r^2 / R^2 (continuous slope at the cut-off radius R) less
 * the near field that near_sum adds exactly at each receiver, to the float8 voxel
 * (A r, g, b, B, G x, y, z, 0) of viewvol/volume.py: A += a * rgb, B += a * mean / r, and
 * G += 2 a mean (l - x) / max(r, r_min)^2 = 2 A_i lhat_i / r_i, the gradient of the light's
 * unmasked 1/r^2 field times its window and emission (camera space). G costs one multiply and
 * three FMAs per light-voxel pair; the factor -2 is applied once at the end.
 * Point lights (cos_half = NO_CONE and lobe 0) skip the emission factor, which is 1 for them;
 * the branch is uniform over the 8 lanes (one light at a time).
 * One work-item computes a row of TILE voxels of its tile with float8 arithmetic: PoCL runs
 * work-items one after another on a core and does not vectorise across them while each
 * walks a light loop, so the vector width is written into the kernel (4x faster, measured).
 * Work-item gid handles row gid % TILE of bin gid / TILE. taps > 1 box-filters along the
 * view ray over one slice spacing ("blur at splat time").
 * frustum = (tan half fov x, tan half fov y, w_near, dw); dims = (nx, ny, nz, tiles_x). */
__kernel void splat(__global const float4 *lights, __global const int *bin_start,
                     __global const int *bin_lights, int4 dims, int tiles_y, float4 frustum,
                     int taps, __global const float8 *far, int4 far_dims, float4 far_map,
                     __global float8 *volume)
{
    int gid = get_global_id(0);
    int g = gid / TILE, row = gid % TILE;
    int tiles_x = dims.w;
    int k = g / (tiles_x * tiles_y);
    if (k >= dims.z) return;
    int rem = g - k * tiles_x * tiles_y;
    int i0 = (rem % tiles_x) * TILE, j = (rem / tiles_x) * TILE + row;
    if (j >= dims.y) return;
    float8 lane = (float8)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f);
    float8 u = ((float)i0 + 0.5f + lane) * (2.0f / (float)dims.x) - 1.0f;
    float v = ((float)j + 0.5f) * 2.0f / (float)dims.y - 1.0f;
    float8 rx = u * frustum.x;
    float ry = v * frustum.y;
    int start = bin_start[g], end = bin_start[g + 1];
    float8 ar = 0.0f, ag = 0.0f, ab = 0.0f, bb = 0.0f, gx = 0.0f, gy = 0.0f, gz = 0.0f;
    float wk = frustum.z + (float)k * frustum.w;
    for (int s = 0; s < taps; ++s) {
        float z = 1.0f / (wk + frustum.w * (((float)s + 0.5f) / (float)taps - 0.5f));
        float8 px = rx * z;
        float py = ry * z, pz = -z;
        for (int e = start; e < end; ++e) {
            __global const float4 *L = lights + 4 * bin_lights[e];
            float4 p0 = L[0], p1 = L[1], p2 = L[2], p3 = L[3];
            float8 dx = px - p0.x;
            float dy = py - p0.y, dz = pz - p0.z;
            float8 r2 = dx * dx + (dy * dy + dz * dz);
            float8 q = r2 * p0.w, qn = r2 * p3.w;
            float8 t = fmax(1.0f - q * q, 0.0f), tn = fmax(1.0f - qn * qn, 0.0f);
            float8 inv_r = rsqrt(fmax(r2, p3.z));
            float8 inv_r2 = inv_r * inv_r;
            float8 a = fmax(t * t - tn * tn, 0.0f) * inv_r2; /* the near field is exact */
            if (p2.w > NO_CONE || p3.y > 0.0f) { /* spot or area: the emission factor */
                float8 c = (dx * p2.x + (dy * p2.y + dz * p2.z)) * inv_r;
                float8 f = clamp((c - p2.w) * p3.x, 0.0f, 1.0f);
                a *= f * f * (3.0f - 2.0f * f) * (1.0f - p3.y + p3.y * fmax(c, 0.0f));
            }
            ar += a * p1.x;
            ag += a * p1.y;
            ab += a * p1.z;
            float8 am = a * p1.w;
            bb += am * inv_r;
            float8 h = am * inv_r2; /* G_i = -2 h d, d = x - l */
            gx += h * dx;
            gy += h * dy;
            gz += h * dz;
        }
    }
    float scale = 1.0f / (float)taps;
    int base = i0 + dims.x * (j + dims.y * k);
    float r_[8], g_[8], b_[8], w_[8], x_[8], y_[8], z_[8];
    vstore8(ar * scale, 0, r_);
    vstore8(ag * scale, 0, g_);
    vstore8(ab * scale, 0, b_);
    vstore8(bb * scale, 0, w_);
    vstore8(gx * (-2.0f * scale), 0, x_);
    vstore8(gy * (-2.0f * scale), 0, y_);
    vstore8(gz * (-2.0f * scale), 0, z_);
    /* The far field (far_field below), trilinearly upsampled: far_map = (coarse x index per
     * unit of u, coarse y per unit of v, coarse slice per unit of w, 1 = on); coarse nodes
     * sit at u = -1 + 2 i / (cnx - 1), so no fine voxel centre lies outside them. */
    float u_[8];
    vstore8(u, 0, u_);
    float fk = (wk - frustum.z) * far_map.z, fj = (v + 1.0f) * far_map.y;
    /* The row's TILE voxels share (fj, fk): interpolate the coarse columns they span in y and
     * slice once (at most TILE + 1 columns, the far field being no finer than the volume; 2
     * at the default 1/16 scale), then each voxel in x. */
    float8 col[TILE + 1];
    int c0 = 0, ncol = 0;
    if (far_map.w > 0.0f) {
        int last = min(i0 + TILE, dims.x) - 1 - i0;
        c0 = clamp((int)((u_[0] + 1.0f) * far_map.x), 0, far_dims.x - 1);
        int c1 = clamp((int)((u_[last] + 1.0f) * far_map.x) + 1, 0, far_dims.x - 1);
        ncol = min(c1 - c0 + 1, TILE + 1);
        for (int c = 0; c < ncol; ++c)
            col[c] = sample_volume(far, far_dims, (float3)((float)(c0 + c), fj, fk));
    }
    for (int x = 0; x < TILE && i0 + x < dims.x; ++x) {
        float8 vox = (float8)(r_[x], g_[x], b_[x], w_[x], x_[x], y_[x], z_[x], 0.0f);
        if (ncol > 0) {
            float fx = clamp((u_[x] + 1.0f) * far_map.x, 0.0f, (float)(far_dims.x - 1));
            int ci = clamp((int)fx - c0, 0, ncol - 1);
            int cn = min(ci + 1, ncol - 1);
            vox += mix(col[ci], col[cn], fx - (float)(c0 + ci));
        }
        volume[base + x] = vox;
    }
}

/* Octahedral map [-1, 1]^2 -> unit directions (the -z half folded outward); its inverse is
 * in table_lookup8. */
inline float3 octa_decode(float2 p)
{
    float3 d = (float3)(p, 1.0f - fabs(p.x) - fabs(p.y));
    if (d.z < 0.0f) {
        float2 s = (float2)(d.x >= 0.0f ? 1.0f : -1.0f, d.y >= 0.0f ? 1.0f : -1.0f);
        d.xy = (1.0f - fabs(d.yx)) * s;
    }
    return normalize(d);
}

/* A cluster's emission table: texel t (octahedral, m x m) of cluster c holds
 * sum over its lights of mean intensity * emission toward the texel's direction (from the
 * light), so a far cluster acts as one point light with a tabulated lobe.
 * lights: camera-space records sorted by cluster; start: CSR by cluster. */
__kernel void far_table(__global const float4 *lights, __global const int *start, int clusters,
                        int m, __global float *table)
{
    int gid = get_global_id(0);
    if (gid >= clusters * m * m) return;
    int c = gid / (m * m), t = gid - c * m * m;
    float2 p = ((float2)((float)(t % m), (float)(t / m)) + 0.5f) * (2.0f / (float)m) - 1.0f;
    float3 d = octa_decode(p);
    float acc = 0.0f;
    for (int e = start[c]; e < start[c + 1]; ++e) {
        __global const float4 *L = lights + 4 * e;
        acc += L[1].w * emission(d, 1.0f, L[2], L[3]);
    }
    table[gid] = acc;
}

/* Bilinear lookup of an m x m emission table for 8 unit directions at once (the octahedral
 * fold with selects, then 32 gathers): the far field's inner loop. */
inline float8 table_lookup8(__global const float *tab, int m, float8 x, float8 y, float8 z)
{
    float8 inv = 1.0f / (fabs(x) + fabs(y) + fabs(z));
    float8 px = x * inv, py = y * inv;
    float8 sx = select((float8)(-1.0f), (float8)(1.0f), isgreaterequal(px, 0.0f));
    float8 sy = select((float8)(-1.0f), (float8)(1.0f), isgreaterequal(py, 0.0f));
    int8 neg = isless(z, 0.0f);
    float8 qx = select(px, (1.0f - fabs(py)) * sx, neg);
    float8 qy = select(py, (1.0f - fabs(px)) * sy, neg);
    float hi = (float)(m - 1);
    float8 fx = clamp((qx + 1.0f) * (0.5f * (float)m) - 0.5f, 0.0f, hi);
    float8 fy = clamp((qy + 1.0f) * (0.5f * (float)m) - 0.5f, 0.0f, hi);
    float8 flx = floor(fx), fly = floor(fy);
    float8 tx = fx - flx, ty = fy - fly;
    int8 ix = convert_int8(flx), iy = convert_int8(fly);
    int8 ix1 = min(ix + 1, m - 1), iy1 = min(iy + 1, m - 1);
    int8 r0 = m * iy, r1 = m * iy1;
    int a00[8], a01[8], a10[8], a11[8];
    vstore8(ix + r0, 0, a00);
    vstore8(ix1 + r0, 0, a01);
    vstore8(ix + r1, 0, a10);
    vstore8(ix1 + r1, 0, a11);
    float v00[8], v01[8], v10[8], v11[8];
    for (int l = 0; l < 8; ++l) {
        v00[l] = tab[a00[l]];
        v01[l] = tab[a01[l]];
        v10[l] = tab[a10[l]];
        v11[l] = tab[a11[l]];
    }
    float8 a = mix(vload8(0, v00), vload8(0, v01), tx);
    float8 b = mix(vload8(0, v10), vload8(0, v11), tx);
    return mix(a, b, ty);
}

/* Add a light's tail to the far field's ambient cube: e4 = 4 x its mean-channel average
 * irradiance (the irradiance of a surface facing it), (dx, dy, dz) the unit vector from the
 * light to the node in camera space; ex, ey, ez are the world axes in camera space, so the
 * cube holds the exact irradiance of surfaces facing world +X, -X, +Y, -Y, +Z, -Z. */
#define AXIS_CUBE(e4, dx, dy, dz) do { \
        float8 cx_ = -((dx) * ex.x + (dy) * ex.y + (dz) * ex.z); \
        float8 cy_ = -((dx) * ey.x + (dy) * ey.y + (dz) * ey.z); \
        float8 cz_ = -((dx) * ez.x + (dy) * ez.y + (dz) * ez.z); \
        xp += (e4) * fmax(cx_, 0.0f); xn += (e4) * fmax(-cx_, 0.0f); \
        yp += (e4) * fmax(cy_, 0.0f); yn += (e4) * fmax(-cy_, 0.0f); \
        zp += (e4) * fmax(cz_, 0.0f); zn += (e4) * fmax(-cz_, 0.0f); \
    } while (0)

/* The far field: every light's tail (1 - window) beyond the near splat, gathered into a
 * coarse volume of cdims = (cnx, cny, cnz, blocks_x) nodes, node (i, j, k) at
 * u = -1 + 2 i / (cnx - 1), v likewise, w = w_near + k * cdw. One work-item is a 2 x 2 x 2
 * block of nodes (float8 lanes: x, then y, then slice), so the per-cluster decision is
 * shared by nearby nodes. Per cluster (clusters: 2 float4 = (centroid xyz, near distance),
 * (rgb / mean of its summed intensity, 0)): where the block's bounding sphere comes within
 * the cluster's near distance (its radius plus max(largest cut-off radius, kappa * radius),
 * host side) each light is added with its tail weight 1 - (1 - q^2)^2 exactly as splat
 * adds its window; beyond it, every light of the cluster is past its cut-off (tail = 1)
 * and the cluster acts as one point at its intensity-weighted centroid with its emission
 * table (far_table). Channels as splat: (A rgb, B, G xyz, 0), G in camera space; and in
 * cube the same tails as an ambient cube in world axes (AXIS_CUBE), which shade reads when
 * the far field is not added into the fine volume.
 * frustum = (tx, ty, w_near, cdw). */
__kernel void far_field(__global const float4 *lights, __global const int *start,
                        __global const float4 *clusters, int n_clusters,
                        __global const float *tables, int m, int4 cdims, int blocks_y,
                        float4 frustum, float4 ex, float4 ey, float4 ez,
                        __global float8 *far, __global float8 *cube)
{
    int g = get_global_id(0);
    int bx = cdims.w;
    int bk = g / (bx * blocks_y);
    if (2 * bk >= cdims.z) return;
    int rem = g - bk * bx * blocks_y;
    int i0 = 2 * (rem % bx), j0 = 2 * (rem / bx), k0 = 2 * bk;
    float8 lane = (float8)(0.0f, 1.0f, 0.0f, 1.0f, 0.0f, 1.0f, 0.0f, 1.0f);
    float8 lane_y = (float8)(0.0f, 0.0f, 1.0f, 1.0f, 0.0f, 0.0f, 1.0f, 1.0f);
    float8 lane_k = (float8)(0.0f, 0.0f, 0.0f, 0.0f, 1.0f, 1.0f, 1.0f, 1.0f);
    /* Clamp lanes past the last node onto it (computed, not written). */
    float8 fi = fmin((float)i0 + lane, (float)(cdims.x - 1));
    float8 fj = fmin((float)j0 + lane_y, (float)(cdims.y - 1));
    float8 fk = fmin((float)k0 + lane_k, (float)(cdims.z - 1));
    float8 z = 1.0f / (frustum.z + fk * frustum.w);
    float8 px = (fi * (2.0f / (float)(cdims.x - 1)) - 1.0f) * frustum.x * z;
    float8 py = (fj * (2.0f / (float)(cdims.y - 1)) - 1.0f) * frustum.y * z;
    float8 pz = -z;
    float px_[8], py_[8], pz_[8];
    vstore8(px, 0, px_);
    vstore8(py, 0, py_);
    vstore8(pz, 0, pz_);
    float3 centre = (float3)(0.0f);
    for (int l = 0; l < 8; ++l) centre += (float3)(px_[l], py_[l], pz_[l]);
    centre *= 0.125f;
    float brad = 0.0f;
    for (int l = 0; l < 8; ++l)
        brad = fmax(brad, length((float3)(px_[l], py_[l], pz_[l]) - centre));
    float8 ar = 0.0f, ag = 0.0f, ab = 0.0f, bb = 0.0f, gx = 0.0f, gy = 0.0f, gz = 0.0f;
    float8 xp = 0.0f, xn = 0.0f, yp = 0.0f, yn = 0.0f, zp = 0.0f, zn = 0.0f;
    for (int c = 0; c < n_clusters; ++c) {
        float4 c0 = clusters[2 * c], c1 = clusters[2 * c + 1];
        if (length(centre - c0.xyz) < c0.w + brad) {
            for (int e = start[c]; e < start[c + 1]; ++e) {
                __global const float4 *L = lights + 4 * e;
                float4 p0 = L[0], p1 = L[1], p2 = L[2], p3 = L[3];
                float8 dx = px - p0.x, dy = py - p0.y, dz = pz - p0.z;
                float8 r2 = dx * dx + dy * dy + dz * dz;
                float8 q = r2 * p0.w;
                float8 t = fmax(1.0f - q * q, 0.0f);
                float8 inv_r = rsqrt(fmax(r2, p3.z));
                float8 inv_r2 = inv_r * inv_r;
                float8 a = (1.0f - t * t) * inv_r2;
                if (p2.w > NO_CONE || p3.y > 0.0f) {
                    float8 cc = (dx * p2.x + dy * p2.y + dz * p2.z) * inv_r;
                    float8 f = clamp((cc - p2.w) * p3.x, 0.0f, 1.0f);
                    a *= f * f * (3.0f - 2.0f * f) * (1.0f - p3.y + p3.y * fmax(cc, 0.0f));
                }
                ar += a * p1.x;
                ag += a * p1.y;
                ab += a * p1.z;
                float8 am = a * p1.w;
                bb += am * inv_r;
                float8 h = am * inv_r2;
                gx += h * dx;
                gy += h * dy;
                gz += h * dz;
                AXIS_CUBE(am * 4.0f, dx * inv_r, dy * inv_r, dz * inv_r);
            }
        } else {
            float8 dx = px - c0.x, dy = py - c0.y, dz = pz - c0.z;
            float8 inv_r = rsqrt(dx * dx + dy * dy + dz * dz);
            float8 am = table_lookup8(tables + c * m * m, m, dx * inv_r, dy * inv_r,
                                      dz * inv_r);
            float8 inv_r2 = inv_r * inv_r;
            am *= inv_r2; /* mean channel */
            ar += am * c1.x;
            ag += am * c1.y;
            ab += am * c1.z;
            bb += am * inv_r;
            float8 h = am * inv_r2;
            gx += h * dx;
            gy += h * dy;
            gz += h * dz;
            AXIS_CUBE(am * 4.0f, dx * inv_r, dy * inv_r, dz * inv_r);
        }
    }
    float r_[8], g_[8], b_[8], w_[8], x_[8], y_[8], zz_[8];
    vstore8(ar, 0, r_);
    vstore8(ag, 0, g_);
    vstore8(ab, 0, b_);
    vstore8(bb, 0, w_);
    vstore8(gx * -2.0f, 0, x_);
    vstore8(gy * -2.0f, 0, y_);
    vstore8(gz * -2.0f, 0, zz_);
    float c_[6][8];
    vstore8(xp, 0, c_[0]);
    vstore8(xn, 0, c_[1]);
    vstore8(yp, 0, c_[2]);
    vstore8(yn, 0, c_[3]);
    vstore8(zp, 0, c_[4]);
    vstore8(zn, 0, c_[5]);
    for (int l = 0; l < 8; ++l) {
        int i = i0 + (l & 1), j = j0 + ((l >> 1) & 1), k = k0 + (l >> 2);
        if (i < cdims.x && j < cdims.y && k < cdims.z) {
            int node = i + cdims.x * (j + cdims.y * k);
            far[node] = (float8)(r_[l], g_[l], b_[l], w_[l], x_[l], y_[l], zz_[l], 0.0f);
            cube[node] = (float8)(c_[0][l], c_[1][l], c_[2][l], c_[3][l], c_[4][l], c_[5][l],
                                  0.0f, 0.0f);
        }
    }
}

/* Shade receivers from the volume. view = rows 0..2 of the world->camera matrix (rigid).
 * frustum as in splat, range = (w_far, margin, 0, 0): a receiver is inside when its depth is
 * within [near, far] widened by the fraction `margin` and |u|, |v| <= 1.
 * mode (its index in MODES of viewvol/shading.py) 0: the talk's formula (1),
 * E = 4 A max(0, N.G^); 1 (default): formula (2), with coherence s = |G| / (2 B). G is the
 * splatted gradient (camera space), trilinearly interpolated like A. taps > 1 supersamples
 * the lookup along the view ray over one slice spacing.
 * With far_map.w > 0 the far field was not added into vol: its ambient cube (far_field) is
 * read at the receiver instead, far_map as in splat, E_far = sum_a n_a^2 cube[a, sign n_a]
 * (world normal n) in the colour of the far A.
 * out.xyz = baked value per channel, out.w = 1 if the receiver lies outside the volume
 * (its value is then the clamped lookup; the host applies the out-of-frustum policy). */
__kernel void shade(__global const float4 *points, __global const float4 *normals, int n,
                    float4 view0, float4 view1, float4 view2, __global const float8 *vol,
                    int4 dims, float4 frustum, float4 range, int mode, int taps,
                    __global const float8 *far, __global const float8 *cube, int4 far_dims,
                    float4 far_map, __global float4 *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float3 P = to_camera(view0, view1, view2, points[gid].xyz, 1.0f);
    float4 nw = (float4)(normals[gid].xyz, 0.0f);
    float3 N = to_camera(view0, view1, view2, nw.xyz, 0.0f);
    float z = fmax(-P.z, 1e-6f);
    float w = 1.0f / z;
    float u = P.x * w / frustum.x, v = P.y * w / frustum.y;
    float w_near = frustum.z, w_far = range.x, dw = frustum.w;
    float lo = w_far * (1.0f - range.y), hi = w_near * (1.0f + range.y);
    int outside = P.z >= 0.0f || w < lo || w > hi || fabs(u) > 1.0f || fabs(v) > 1.0f;
    float3 sx = (float3)(0.5f * dims.x, 0.5f * dims.y, 1.0f / dw);
    float8 V = (float8)(0.0f);
    for (int s = 0; s < taps; ++s) {
        /* Supersample along the view ray: same u, v; depth spread over one slice. */
        float ws = w + dw * (((float)s + 0.5f) / (float)taps - 0.5f);
        float3 f = (float3)((u + 1.0f) * sx.x - 0.5f, (v + 1.0f) * sx.y - 0.5f,
                            (ws - w_near) * sx.z);
        V += sample_volume(vol, dims, f);
    }
    V /= (float)taps;
    float4 A = V.lo;
    float3 grad = V.s456;
    float glen = length(grad);
    float mean = dot(A.xyz, (float3)(1.0f / 3.0f));
    float c = glen > 0.0f ? dot(N, grad) / glen : 0.0f;
    float s = mode == 0 ? 1.0f : (A.w > 0.0f ? clamp(glen / (2.0f * A.w), 0.0f, 1.0f) : 0.0f);
    float3 E = fmax(A.xyz, 0.0f) * (4.0f * s * fmax(c, 0.0f) + (1.0f - s) * (1.0f - s * fabs(c)));
    E = mean > 0.0f ? E : (float3)(0.0f);
    if (far_map.w > 0.0f) { /* the far field's ambient cube, in world axes */
        float3 fc = (float3)((u + 1.0f) * far_map.x, (v + 1.0f) * far_map.y,
                             (w - w_near) * far_map.z);
        float8 Fa = sample_volume(far, far_dims, fc), Fc = sample_volume(cube, far_dims, fc);
        float3 nn = nw.xyz * nw.xyz;
        float e = nn.x * (nw.x >= 0.0f ? Fc.s0 : Fc.s1) + nn.y * (nw.y >= 0.0f ? Fc.s2 : Fc.s3) +
                  nn.z * (nw.z >= 0.0f ? Fc.s4 : Fc.s5);
        float fmean = dot(Fa.s012, (float3)(1.0f / 3.0f));
        if (fmean > 0.0f)
            E += fmax(e, 0.0f) * fmax(Fa.s012, 0.0f) / fmean;
    }
    out[gid] = (float4)(E, (float)outside);
}

/* The exact unshadowed sum over every light (no cut-off): the out-of-frustum fallback.
 * Lights are packed as for splat but in world space; points/normals are world space. */
__kernel void exact(__global const float4 *points, __global const float4 *normals,
                    __global const int *index, int n, __global const float4 *lights,
                    int light_count, __global float4 *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    int r = index[gid];
    float3 P = points[r].xyz, N = normals[r].xyz;
    float3 acc = (float3)(0.0f);
    for (int e = 0; e < light_count; ++e)
        acc += light_irradiance(P - lights[4 * e].xyz, N, lights + 4 * e);
    out[gid] = (float4)(acc, 0.0f);
}

/* The near field, exactly: per receiver, the sum over the lights within their near radius
 * Rn of window (1 - qn^2)^2 times the light's exact irradiance (light_irradiance). The lights
 * are hashed into a grid of cells no smaller than the largest Rn (viewvol/near.py:
 * grid = (origin xyz, cell size), gdims its cells, CSR cell_start / cell_lights), so a
 * receiver reads its cell and the 26 around it. lights are camera-space records; view as in
 * shade. out.xyz = the near light, out.w = how many lights were near. */
__kernel void near_sum(__global const float4 *points, __global const float4 *normals, int n,
                       float4 view0, float4 view1, float4 view2,
                       __global const float4 *lights, __global const int *cell_start,
                       __global const int *cell_lights, float4 grid, int4 gdims,
                       __global float4 *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float3 P = to_camera(view0, view1, view2, points[gid].xyz, 1.0f);
    float3 N = to_camera(view0, view1, view2, normals[gid].xyz, 0.0f);
    int3 c = convert_int3(floor((P - grid.xyz) / grid.w));
    float3 acc = (float3)(0.0f);
    int near = 0;
    for (int z = max(c.z - 1, 0); z <= min(c.z + 1, gdims.z - 1); ++z) {
        for (int y = max(c.y - 1, 0); y <= min(c.y + 1, gdims.y - 1); ++y) {
            for (int x = max(c.x - 1, 0); x <= min(c.x + 1, gdims.x - 1); ++x) {
                int cell = x + gdims.x * (y + gdims.y * z);
                for (int e = cell_start[cell]; e < cell_start[cell + 1]; ++e) {
                    __global const float4 *L = lights + 4 * cell_lights[e];
                    float3 d = P - L[0].xyz;
                    float qn = dot(d, d) * L[3].w;
                    if (qn >= 1.0f) continue;
                    acc += (1.0f - qn * qn) * (1.0f - qn * qn) * light_irradiance(d, N, L);
                    ++near;
                }
            }
        }
    }
    out[gid] = (float4)(acc, (float)near);
}
