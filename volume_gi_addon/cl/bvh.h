/* Exact ray queries against triangles: the triangle tests, and the traversal of the linear
 * BVH volume_gi_addon/bvh.py builds. Include common.h first (FAR_AWAY). */
#ifndef VOLUME_GI_BVH_H
#define VOLUME_GI_BVH_H

#define BARY_EPS 1e-5f
#define NO_HIT (-FAR_AWAY)  /* line_hits' miss: finite, as -cl-fast-relaxed-math assumes */
/* BVH_STACK (volume_gi_addon/bvh.py): the deepest tree a traversal's stack holds. */

/* Where the line a + tv + s d meets the triangle of corner a and edges e1, e2
 * (Moller-Trumbore, barycentrics allowed BARY_EPS beyond its edges): s, or NO_HIT. */
inline float line_hits(float3 tv, float3 d, float3 e1, float3 e2)
{
    float3 pv = cross(d, e2), qv = cross(tv, e1);
    float det = dot(e1, pv);  /* -(d . n) * |e1 x e2| */
    if (det == 0.0f) return NO_HIT;
    float u = dot(tv, pv) / det, v = dot(d, qv) / det;
    if (u < -BARY_EPS || v < -BARY_EPS || u + v > 1.0f + BARY_EPS) return NO_HIT;
    return dot(e2, qv) / det;
}

/* The squared distance from a + tv to the nearest corner of the triangle a, a + e1, a + e2
 * (a receiver whose point is a corner of a face owns that face). */
inline float corner_distance2(float3 tv, float3 e1, float3 e2)
{
    return fmin(fmin(dot(tv, tv), dot(tv - e1, tv - e1)), dot(tv - e2, tv - e2));
}

/* Where the ray p + t dir, t >= 0 (inv = 1 / dir), enters the box lo..hi, or FAR_AWAY. */
inline float box_entry(float3 lo, float3 hi, float3 p, float3 inv)
{
    float3 t0 = (lo - p) * inv, t1 = (hi - p) * inv;
    float3 near3 = fmin(t0, t1), far3 = fmax(t0, t1);
    float enter = fmax(fmax(near3.x, near3.y), fmax(near3.z, 0.0f));
    float leave = fmin(fmin(far3.x, far3.y), far3.z);
    return enter <= leave ? enter : FAR_AWAY;
}

/* Where the ray p + s dir, touch < s < reach, meets triangle k (in leaf order) of `frames`,
 * which p is not a corner of: s, or FAR_AWAY. */
inline float triangle_hit(float3 p, float3 dir, float touch, float reach,
                          __global const float4 *frames, int k)
{
    __global const float4 *f = frames + 4 * k;
    float3 tv = p - f[0].xyz, e1 = f[1].xyz, e2 = f[2].xyz;
    float s = line_hits(tv, dir, e1, e2);
    return s > touch && s < reach && corner_distance2(tv, e1, e2) > touch * touch ? s
                                                                                 : FAR_AWAY;
}

inline bool triangle_blocks(float3 p, float3 dir, float touch, float reach,
                            __global const float4 *frames, int k)
{
    return triangle_hit(p, dir, touch, reach, frames, k) < FAR_AWAY;
}

/* The first triangle found (its leaf-order index) that the ray p + s dir, touch < s < reach,
 * meets and p is not a corner of, or -1 (any hit, the nearer child first; reach FAR_AWAY:
 * to the scene's end). nodes: the BVH (4 float4 per internal node: left lo, hi, right lo,
 * hi, the child index in each lo's w); frames: per triangle in leaf order its corner, edges
 * and normal. With `nearest` the walk goes on, each hit shortening the ray, to the nearest
 * triangle, and *at is where the ray meets it (reach where it meets none). */
inline int bvh_ray_walk(float3 p, float3 dir, float touch, float reach,
                        __global const float4 *nodes, __global const float4 *frames,
                        bool nearest, float *at)
{
    int found = -1;
    float3 safe = copysign(fmax(fabs(dir), 1e-12f), dir);
    float3 inv = 1.0f / safe;
    int stack[BVH_STACK];
    int top = 0, node = 0;
    while (true) {
        __global const float4 *nd = nodes + 4 * node;
        int child[2] = {as_int(nd[0].w), as_int(nd[2].w)};
        float enter[2];
        for (int side = 0; side < 2; ++side) {
            enter[side] = box_entry(nd[2 * side].xyz, nd[2 * side + 1].xyz, p, inv);
            if (enter[side] >= reach) enter[side] = FAR_AWAY;
            if (enter[side] < FAR_AWAY && child[side] < 0) {
                float hit = triangle_hit(p, dir, touch, reach, frames, ~child[side]);
                if (hit < FAR_AWAY) {
                    found = ~child[side];
                    if (!nearest) return found;
                    reach = hit;
                }
                enter[side] = FAR_AWAY;
            }
        }
        bool a = enter[0] < FAR_AWAY, b = enter[1] < FAR_AWAY;
        if (a && b) {
            int first = enter[0] <= enter[1] ? 0 : 1;
            stack[top++] = child[1 - first];
            node = child[first];
        } else if (a || b) {
            node = child[a ? 0 : 1];
        } else {
            if (top == 0) {
                *at = reach;
                return found;
            }
            node = stack[--top];
        }
    }
}

inline int bvh_ray_blocker(float3 p, float3 dir, float touch, float reach,
                           __global const float4 *nodes, __global const float4 *frames)
{
    float at;
    return bvh_ray_walk(p, dir, touch, reach, nodes, frames, false, &at);
}

/* Where the ray p + s dir, touch < s < reach, first meets a triangle p is not a corner of;
 * reach where it meets none. */
inline float bvh_ray_nearest(float3 p, float3 dir, float touch, float reach,
                             __global const float4 *nodes, __global const float4 *frames)
{
    float at;
    bvh_ray_walk(p, dir, touch, reach, nodes, frames, true, &at);
    return at;
}

inline bool bvh_ray_blocked(float3 p, float3 dir, float touch, float reach,
                            __global const float4 *nodes, __global const float4 *frames)
{
    return bvh_ray_blocker(p, dir, touch, reach, nodes, frames) >= 0;
}

/* bvh_ray_blocked, trying first the triangle that blocked the last ray (*last, -1: none) and
 * keeping the one that blocks this one: rays from one point toward nearby points of a light
 * are mostly blocked by the same triangle, which then costs one test instead of a walk. The
 * answer is the walk's. */
inline bool bvh_ray_blocked_after(float3 p, float3 dir, float touch, float reach,
                                  __global const float4 *nodes, __global const float4 *frames,
                                  int *last)
{
    if (*last >= 0 && triangle_blocks(p, dir, touch, reach, frames, *last))
        return true;
    int k = bvh_ray_blocker(p, dir, touch, reach, nodes, frames);
    if (k >= 0)
        *last = k;
    return k >= 0;
}

/* A walk over the leaves whose boxes overlap a box: nodes and leaves to visit (a leaf ~k).
 * {{0}, 1} starts at the root; each node popped pushes at most two, so the stack holds at
 * most one more than the tree's depth. */
typedef struct {
    int stack[BVH_STACK + 2];
    int top;
} BvhWalk;

/* The next leaf (its triangle, in leaf order) of `walk` whose box overlaps lo..hi, or -1
 * once there is none. */
inline int bvh_next_overlap(BvhWalk *walk, float3 lo, float3 hi, __global const float4 *nodes)
{
    while (walk->top > 0) {
        int item = walk->stack[--walk->top];
        if (item < 0) return ~item;
        __global const float4 *nd = nodes + 4 * item;
        for (int side = 0; side < 2; ++side) {
            float4 box_lo = nd[2 * side];
            if (all(box_lo.xyz <= hi) && all(nd[2 * side + 1].xyz >= lo))
                walk->stack[walk->top++] = as_int(box_lo.w);
        }
    }
    return -1;
}

/* Radians off a receiver's frame axis T where turns about its normal are split (its sides
 * below, the filter's free ways in cl/neighbours.cl): not along a grid's axes, where
 * rounding would choose a grid's neighbours' turn. */
#define SIDE_TURN 0.1234f

#ifdef SIDES
/* A receiver's sides (docs/design.md, Traced sky): the unit directions, along its tangent
 * plane, into its own faces (those it is a corner of that face its way), one per SIDES-th
 * of the turn about its normal that holds any: the mean direction of those faces'
 * centroids. A Cycles bake lights each face corner from a point inside that face; rays
 * that start into the sides in turn (ray_start) see, at a vertex a thin wall stands on,
 * from both of the wall's sides, as its corners do. */
#define OWN_FACING 0.5f  /* an own face faces the receiver's way: N . n above this */

/* From receiver p (unit normal d) to the centroid of the triangle a, a + e1, a + e2, along
 * its tangent plane: the way into that face, for sides_add. */
inline float3 toward_face(float3 p, float3 d, float3 a, float3 e1, float3 e2)
{
    float3 to = a + (e1 + e2) / 3.0f - p;
    return to - dot(to, d) * d;
}

inline void sides_clear(float3 *side)
{
    for (int i = 0; i < SIDES; ++i)
        side[i] = (float3)(0.0f);
}

/* Add an own face whose centroid lies `to` from the receiver along its tangent plane
 * (T, B: frame_of its normal). */
inline void sides_add(float3 *side, float3 to, float3 T, float3 B)
{
    float turn = atan2(dot(to, B), dot(to, T)) + M_PI_F + SIDE_TURN;
    side[(int)(turn * ((float)SIDES / (2.0f * M_PI_F))) % SIDES] += to;
}

/* The receiver's record, 1 + SIDES float4s at `o`: (flag, m, 0, 0), then its m sides'
 * unit directions, zeros after them. */
inline void sides_store(__global float4 *o, const float3 *side, float flag)
{
    int m = 0;
    for (int i = 0; i < SIDES; ++i)
        if (dot(side[i], side[i]) > 0.0f)
            o[1 + m++] = (float4)(normalize(side[i]), 0.0f);
    for (int i = m; i < SIDES; ++i)
        o[1 + i] = (float4)(0.0f);
    o[0] = (float4)(flag, (float)m, 0.0f, 0.0f);
}

/* Ray j's start from receiver P (unit normal N, its record `faces`): `into` metres into
 * its sides in turn and as far along N (a start in the tangent plane lies under the faces
 * of a concave vertex), or `lift` metres along N for a receiver without sides (inside a
 * face: a texel). */
inline float3 ray_start(float3 P, float3 N, __global const float4 *faces, int j, float lift,
                        float into)
{
    int m = (int)faces[0].y;
    return P + (m > 0 ? into * (N + faces[1 + j % m].xyz) : lift * N);
}
#endif

#endif
