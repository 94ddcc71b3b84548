/* Receivers' nearest neighbours and the surface filter over them (volume_gi_addon/
 * neighbours.py; docs/design.md, Filtered sky). NEIGHBOURS (the lists' length), SECTORS
 * (the free ways round a receiver's normal) and BVH_STACK come from Python. */
#include "common.h"
#include "bvh.h"

#define EDGE 0.13533528f  /* exp(-2), the distance weight's value at d = 2 s, taken off it:
                            * it falls to 0 there, so which of several equally near
                            * neighbours make the list does not matter */
#define LIFT 0.25f  /* its rays run this share of their reach off its surface */
#define PAST 1.1f  /* a neighbour counts as seen while nearer than this share of the way's
                    * end: one on a wall's foot (a floor vertex the wall stands on) is not */

/* Candidates for each receiver's NEIGHBOURS nearest: the `window` receivers either side of
 * it in `order` (a Morton order of the points; `rank` its inverse), merged into the sorted
 * list it has (`first`: none yet). lists[r * NEIGHBOURS + i]: the i-th nearest found, -1
 * where fewer were; dist2 the squared distances, ascending (FAR_AWAY for none). */
__kernel void nearest_in_window(__global const float4 *points, int n,
                                __global const int *order, __global const int *rank,
                                int window, int first, __global int *lists,
                                __global float *dist2)
{
    int r = get_global_id(0);
    if (r >= n) return;
    int best[NEIGHBOURS];
    float d2[NEIGHBOURS];
    for (int i = 0; i < NEIGHBOURS; ++i) {
        best[i] = first ? -1 : lists[r * NEIGHBOURS + i];
        d2[i] = first ? FAR_AWAY : dist2[r * NEIGHBOURS + i];
    }
    float3 p = points[r].xyz;
    int at = rank[r];
    for (int s = max(at - window, 0); s <= min(at + window, n - 1); ++s) {
        int j = order[s];
        float3 e = points[j].xyz - p;
        float d = dot(e, e);
        if (j == r || !(d < d2[NEIGHBOURS - 1])) continue;
        bool known = false;  /* one order's window holds each receiver once */
        for (int i = 0; i < NEIGHBOURS && !first && !known; ++i)
            known = best[i] == j;
        if (known) continue;
        int i = NEIGHBOURS - 1;
        for (; i > 0 && d2[i - 1] > d; --i) {
            d2[i] = d2[i - 1];
            best[i] = best[i - 1];
        }
        d2[i] = d;
        best[i] = j;
    }
    for (int i = 0; i < NEIGHBOURS; ++i) {
        lists[r * NEIGHBOURS + i] = best[i];
        dist2[r * NEIGHBOURS + i] = d2[i];
    }
}

/* Each receiver's free way along its surface, for surface_filter: SECTORS rays along its
 * tangent plane (the first SIDE_TURN off its frame's T), lifted LIFT of their reach 2 s
 * PAST off it (s: its filter's `width`), each to the nearest triangle (the BVH `nodes` over
 * `frames`, cl/bvh.h) beyond `touch` metres, or the reach. out[r * SECTORS + k]: ray k's. */
__kernel void free_ways(__global const float4 *points, __global const float4 *normals, int n,
                        __global const float *width, __global const float4 *nodes,
                        __global const float4 *frames, float touch, __global float *out)
{
    int r = get_global_id(0);
    if (r >= n) return;
    float3 p = points[r].xyz, N = normals[r].xyz, T, B;
    frame_of(N, &T, &B);
    float reach = 2.0f * width[r] * PAST;
    float3 from = p + (LIFT * reach) * N;
    for (int k = 0; k < SECTORS; ++k) {
        float a = (float)k * (6.28318531f / (float)SECTORS) + SIDE_TURN;
        out[r * SECTORS + k] = reach > 0.0f ?
            bvh_ray_nearest(from, cos(a) * T + sin(a) * B, touch, reach, nodes, frames) : 0.0f;
    }
}

/* Each receiver's `values` averaged with its neighbours' (`lists`, nearest_in_window's) on
 * its own surface: weights exp(-d^2 / 2 s^2) - EDGE over the distance d, (N . N')^8 over the
 * normals and exp(-z^2 / 2 (s/4)^2) over the height z of the neighbour off the receiver's
 * tangent plane, within d <= 2 s (s: its `width`; 0 keeps its own value), of the
 * neighbours whose `source` weight is not 0 (the receiver itself weighs 1) and that it sees
 * along its surface: nearer, times PAST, than both of its `free` ways (free_ways) about the
 * neighbour's direction (a wall standing on a floor parts the floor's two sides). */
__kernel void surface_filter(__global const float4 *points, __global const float4 *normals,
                             int n, __global const float4 *values,
                             __global const float *source, __global const int *lists,
                             __global const float *width, __global const float *free,
                             __global float4 *out)
{
    int r = get_global_id(0);
    if (r >= n) return;
    float s = width[r];
    float4 own = values[r];
    if (!(s > 0.0f)) {
        out[r] = own;
        return;
    }
    __global const int *list = lists + r * NEIGHBOURS;
    __global const float *way = free + r * SECTORS;
    float3 p = points[r].xyz, N = normals[r].xyz, T, B;
    frame_of(N, &T, &B);
    float clear = way[0];  /* a neighbour nearer than the shortest way needs no sector */
    for (int k = 1; k < SECTORS; ++k)
        clear = fmin(clear, way[k]);
    float inv_d = 0.5f / (s * s), inv_z = 8.0f / (s * s);
    float4 sum = own;
    float total = 1.0f;
    for (int i = 0; i < NEIGHBOURS; ++i) {
        int j = list[i];
        if (j < 0) break;
        float3 e = points[j].xyz - p, Nj = normals[j].xyz;
        float d = dot(e, e), z = dot(e, N), facing = dot(N, Nj);
        if (d > 4.0f * s * s || facing <= 0.0f || source[j] == 0.0f) continue;
        float x = dot(e, T), y = dot(e, B), along = PAST * sqrt(x * x + y * y);
        if (along >= clear) {
            float sector = (atan2pi(y, x) - SIDE_TURN / M_PI_F) * (0.5f * (float)SECTORS);
            int k0 = ((int)floor(sector) + SECTORS) % SECTORS;
            if (along >= fmin(way[k0], way[(k0 + 1) % SECTORS])) continue;
        }
        float f2 = facing * facing, f4 = f2 * f2;
        float w = source[j] * f4 * f4 * (exp(-d * inv_d) - EDGE) * exp(-z * z * inv_z);
        sum += w * values[j];
        total += w;
    }
    out[r] = sum / total;
}
