/* Sky light: the talk's cone traces through a blurred SDF pyramid (technique 2), the traced
 * model's rays through the BVH (cl/bvh.h), the covered receivers and the suns' shadows. */
#include "common.h"
#include "bvh.h"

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
 * out.xyz = visibility per channel (multiply by the sky colour on the host), out.w the same
 * from the plain SDF (no colour bleeding). */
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
    float3 T, B;
    frame_of(axis, &T, &B);
    float cone_sin = sqrt(max(0.0f, 1.0f - cone_cos * cone_cos));
    float4 total = (float4)(0.0f);
    float weight = 0.0f;
    for (int c = 0; c < cones; ++c) {
        float3 dir = axis;
        if (c > 0) {
            float phi = 6.28318530718f * (float)(c - 1) / (float)(cones - 1);
            dir = cone_cos * axis + cone_sin * (cos(phi) * T + sin(phi) * B);
        }
        float facing = dot(dir, N);
        if (facing <= 0.0f) continue;
        float4 excess = (float4)(0.0f);
        float d = d0;
        for (int i = 0; i < steps; ++i, d *= 2.0f) {
            float4 s = sample_level(pyramid, levels, min(i, level_count - 1), origin_h,
                                    grid_hi.xyz, P + (d * h) * dir);
            excess += fmax(s / h + offset + d * facing, 0.0f);
        }
        total += facing * exp(-k * excess);
        weight += facing;
    }
    /* A face pressed onto another object starts its trace inside it, where every cone then
     * runs on through empty space beyond a thin slab and sees sky. Its own start point tells:
     * on an open surface S(P) = -offset, inside something it is higher. CONTACT_K = 4 per
     * voxel of excess (measured on the demo scene: relative RMSE vs Cycles 0.296 -> 0.259). */
    float4 start = sample_level(pyramid, levels, 0, origin_h, grid_hi.xyz, P);
    float4 contact = exp(-CONTACT_K * fmax(start / h + offset, 0.0f));
    out[gid] = weight > 0.0f ? contact * total / weight : (float4)(0.0f);
}

/* The turn, radians, that a hash h gives a spiral of rays. */
inline float hash_turn(uint h)
{
    return (float)(h >> 8) * (6.28318531f / 16777216.0f);
}

/* A receiver is covered when the segment P .. P + reach N meets a triangle beyond `touch`,
 * or touches one lying along its surface (|t| <= touch, P in the triangle, |N . n| >
 * -CONTACT_FACING), not one of its own, while a solid lies on either side of P (the SDF a
 * voxel along N or -N is inside) for one facing it, or within `reach` ahead of P for one
 * facing its way: a solid's face pressed onto another surface, or a surface under a solid,
 * whichever way the solid is wound. Own faces have P as a corner and face its way; one P
 * lies inside (a texel's) faces its way with its solid behind; a sheet's reversed twin
 * faces it with no solid on either side. The triangles read are the BVH's leaves whose
 * boxes overlap the segment's, grown by `touch` (`nodes`, `frames` in leaf order).
 * Per receiver its record of 1 + SIDES float4s (sides_store, cl/bvh.h): whether it is
 * covered, then its sides, the ways into its own faces the rays start along (ray_start).
 * The solids (`volumes`, `levels`, `solids`, `count`: inside_any; h the scene's voxel)
 * say what is inside. */
#define CONTACT_FACING (-OWN_FACING)
#define SOLID_RECORD 7  /* solids.RECORD */

/* Whether world point x lies inside any of `count` solids (solids.py): each one's
 * record (SOLID_RECORD float4s: its grid's origin and voxel, its upper corner with its slot
 * in `levels` in w, the rows of its world -> own-space matrix, the world box it lies in)
 * maps x into its own space, where its level 0's sign (sample_level, level records
 * `levels`, volumes back to back in `volumes`) is positive inside. */
inline bool inside_any(float3 x, __global const float4 *volumes, __global const int4 *levels,
                       __global const float4 *solids, int count)
{
    for (int o = 0; o < count; ++o) {
        __global const float4 *s = solids + SOLID_RECORD * o;
        if (any(x < s[5].xyz) || any(x > s[6].xyz)) continue;
        float4 xw = (float4)(x, 1.0f);
        float3 own = (float3)(dot(s[2], xw), dot(s[3], xw), dot(s[4], xw));
        if (sample_level(volumes, levels + (int)s[1].w, 0, s[0], s[1].xyz, own).w > 0.0f)
            return true;
    }
    return false;
}

__kernel void covered(__global const float4 *points, __global const float4 *normals, int n,
                      __global const float4 *volumes, __global const int4 *levels,
                      __global const float4 *solids, int count,
                      __global const float4 *nodes, __global const float4 *frames, float reach,
                      float touch, float h, __global float4 *out)
{
    int r = get_global_id(0);
    if (r >= n) return;
    float3 p = points[r].xyz, d = normals[r].xyz;
    float3 end = p + reach * d;
    float3 lo = fmin(p, end) - touch, hi = fmax(p, end) + touch;
    float3 T, B;
    frame_of(d, &T, &B);
    BvhWalk walk = {{0}, 1};
    int hit = 0;
    float3 inward = (float3)(0.0f), side[SIDES];
    sides_clear(side);
    float spread = 0.0f;
    int contact = 0, ahead = 0;
    for (int k; !hit && (k = bvh_next_overlap(&walk, lo, hi, nodes)) >= 0;) {
        __global const float4 *f = frames + 4 * k;
        float3 a = f[0].xyz, e1 = f[1].xyz, e2 = f[2].xyz, nt = f[3].xyz;
        /* Where the segment's line meets the triangle's plane, first. */
        float3 tv = p - a;
        float dn = dot(d, nt), dp = dot(tv, nt);
        if (fabs(dn) <= 1e-4f || -dp / dn < -touch || -dp / dn > reach) continue;
        float s = line_hits(tv, d, e1, e2);
        if (s == NO_HIT) continue;
        bool touching = fabs(s) <= touch;
        float corner = corner_distance2(tv, e1, e2);
        if (s > touch && s <= reach) hit = 1;
        else if (touching && dn > -CONTACT_FACING && corner <= touch * touch) {
            /* One of its own faces: they say which way its surface lies. */
            float3 to = toward_face(p, d, a, e1, e2);
            inward += to;
            spread += length(to);
            sides_add(side, to, T, B);
        } else if (touching && dn < CONTACT_FACING)
            contact = 1;
        else if (touching && dn > -CONTACT_FACING)
            ahead = 1;
    }
    /* A solid beside the point, looked for a voxel along N and -N from a voxel into
     * its own surface (at an edge of a box's base the point itself lies on the side faces). */
    if (!hit && (contact || ahead)) {
        /* inward / spread: the unit direction into its surface times how one-sided it is */
        float3 q = spread > 0.0f ? p + (h / spread) * inward : p;
        float3 ahead_of = h * d;
        /* One lying along it may be its own face (a texel's): only a solid within `reach`
         * ahead, as a segment would meet, covers it. */
        if (contact)
            hit = inside_any(q + ahead_of, volumes, levels, solids, count) ||
                  inside_any(q - ahead_of, volumes, levels, solids, count);
        else
            hit = inside_any(q + reach * d, volumes, levels, solids, count);
    }
    sides_store(out + r * (1 + SIDES), side, hit ? 1.0f : 0.0f);
}

/* A sun's shadow at each receiver: the share of its rays toward the sun's disc (`sun`.xyz
 * the unit direction to its centre, .w the tangent of its half-angle; one ray: the centre)
 * that no triangle blocks, 0 for those below the receiver's tangent plane. The rays are a
 * spiral of `rays` over the disc turned by a hash of the receiver, so a soft shadow's edge
 * is noise, not bands, and at least one per side (`faces`, covered()), each from its
 * receiver's point `into` metres into that side and as far off its surface (ray_start).
 * out.x: the share. */
__kernel void sun_shadow(__global const float4 *points, __global const float4 *normals, int n,
                         __global const float4 *faces, float into,
                         __global const float4 *nodes, __global const float4 *frames,
                         float4 sun, int rays, float touch, __global float4 *out)
{
    int r = get_global_id(0);
    if (r >= n) return;
    float3 p = points[r].xyz, N = normals[r].xyz, L = sun.xyz;
    __global const float4 *own = faces + r * (1 + SIDES);
    float3 T, B;
    frame_of(L, &T, &B);
    float turn = hash_turn(receiver_hash(r));
    int clear = 0, count = max(rays, (int)own[0].y);
    for (int j = 0; j < count; ++j) {
        int i = j % rays;
        float u = rays > 1 ? ((float)i + 0.5f) / (float)rays : 0.0f;
        float phi = 2.39996322973f * (float)i + turn;
        float3 dir = normalize(L + (sun.w * sqrt(u)) * (cos(phi) * T + sin(phi) * B));
        if (dot(dir, N) <= 0.0f) continue;
        clear += !bvh_ray_blocked(ray_start(p, N, own, j, 0.0f, into), dir, touch, FAR_AWAY,
                                  nodes, frames);
    }
    out[r] = (float4)((float)clear / (float)count, 0.0f, 0.0f, 0.0f);
}

/* Cone c of `cones` about N (frame T, B) of receiver r: the cosine-distributed spiral of
 * sky_traced, turned about N and its rings shifted within their strata by the receiver's
 * hash, so that neighbours sample different directions and their error is noise that
 * surface_filter (cl/neighbours.cl) averages away, not a pattern they share. */
inline float3 cone_direction(int receiver, float3 N, float3 T, float3 B, int c, int cones)
{
    uint h = receiver_hash(receiver);
    float u = ((float)c + (float)(h & 255u) * (1.0f / 256.0f)) / (float)cones;
    float phi = 2.39996322973f * (float)c + hash_turn(h);
    float r = sqrt(u);
    return r * cos(phi) * T + r * sin(phi) * B + sqrt(1.0f - u) * N;
}

/* Sky visibility along rays (docs/design.md, Traced sky): from each receiver, `cones` rays,
 * one along the axis of each cone of the spiral above, started `offset` metres off its
 * surface and as far into its sides in turn (ray_start of its covered() record `faces`),
 * each blocked by any triangle it meets (the BVH `nodes` over `frames`, cl/bvh.h) beyond
 * `touch` metres, to the scene's end. cone_vis[r * (cones + 1) + c]: ray c's visibility, 0
 * or 1; [r * (cones + 1) + cones]: the harmonic mean over all the rays of the distance to
 * the nearest blocker (what surface_filter's width reads: the nearest, not the first the
 * walk finds, so that it does not hang on the tree), an open ray's infinite; FAR_AWAY when
 * none is blocked. The spiral turns by the hash of each receiver's `index` among all. */
__kernel void sky_traced(__global const float4 *points, __global const float4 *normals, int n,
                         __global const int *index, __global const float4 *faces, float offset,
                         __global const float4 *nodes, __global const float4 *frames, int cones,
                         float touch, __global float *cone_vis)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float3 P = points[gid].xyz, N = normals[gid].xyz;
    __global const float4 *own = faces + gid * (1 + SIDES);
    float3 T, B;
    frame_of(N, &T, &B);
    __global float *vis = cone_vis + gid * (cones + 1);
    float inverse_sum = 0.0f;
    for (int c = 0; c < cones; ++c) {
        float3 start = ray_start(P, N, own, c, offset, offset);
        float3 dir = cone_direction(index[gid], N, T, B, c, cones);
        float at = bvh_ray_nearest(start, dir, touch, FAR_AWAY, nodes, frames);
        vis[c] = at < FAR_AWAY ? 0.0f : 1.0f;
        inverse_sum += at < FAR_AWAY ? 1.0f / at : 0.0f;
    }
    vis[cones] = inverse_sum > 0.0f ? (float)cones / inverse_sum : FAR_AWAY;
}

/* The world's radiance toward unit d from an equirectangular map (Blender's: u = 1/2 -
 * atan2(y, x) / 2 pi across, v = 1 - acos(z) / pi up from its bottom row), bilinear,
 * wrapping in u. */
inline float3 world_radiance(__global const float4 *env, int4 dims, float3 d)
{
    float u = 0.5f - atan2(d.y, d.x) * (0.5f / M_PI_F);
    float v = 1.0f - acos(clamp(d.z, -1.0f, 1.0f)) / M_PI_F;
    float x = u * (float)dims.x - 0.5f, y = clamp(v * (float)dims.y - 0.5f, 0.0f,
                                                    (float)(dims.y - 1));
    int x0 = (int)floor(x), y0 = (int)y;
    float fx = x - (float)x0, fy = y - (float)y0;
    int y1 = min(y0 + 1, dims.y - 1);
    int xa = ((x0 % dims.x) + dims.x) % dims.x, xb = (xa + 1) % dims.x;
    float4 c = mix(mix(env[y0 * dims.x + xa], env[y0 * dims.x + xb], fx),
                   mix(env[y1 * dims.x + xa], env[y1 * dims.x + xb], fx), fy);
    return c.xyz;
}

/* The sky at each receiver from its cones' visibility (sky_traced) and the world `env`
 * (an equirectangular map already averaged over a cone's width): out.xyz = the mean over
 * the cones of visibility x radiance toward the cone, out.w = the mean visibility. */
__kernel void sky_weigh(__global const float4 *normals, int n, __global const float *cone_vis,
                        __global const float4 *env, int4 env_dims, int cones,
                        __global float4 *out)
{
    int gid = get_global_id(0);
    if (gid >= n) return;
    float3 N = normals[gid].xyz;
    float3 T, B;
    frame_of(N, &T, &B);
    float3 sum = (float3)(0.0f);
    float seen = 0.0f;
    for (int c = 0; c < cones; ++c) {
        float v = cone_vis[gid * cones + c];
        sum += v * world_radiance(env, env_dims, cone_direction(gid, N, T, B, c, cones));
        seen += v;
    }
    float k = 1.0f / (float)cones;
    out[gid] = (float4)(k * sum, k * seen);
}
