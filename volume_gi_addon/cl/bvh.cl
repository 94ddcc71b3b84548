/* Building the BVH of volume_gi_addon/bvh.py by locally-ordered clustering (Meister and
 * Bittner 2018). */

/* The leaves, in Morton order: leaf k is triangle order[k] of `corners` (3 float4s each):
 * its box lo..hi and its frame (its corner, two edges and unit normal, 0 for a degenerate
 * one: the layout the triangle tests of cl/bvh.h read). */
__kernel void bvh_leaves(__global const float4 *corners, __global const int *order, int n,
                         __global float4 *lo, __global float4 *hi, __global float4 *frames)
{
    int k = get_global_id(0);
    if (k >= n) return;
    __global const float4 *t = corners + 3 * order[k];
    float3 a = t[0].xyz, b = t[1].xyz, c = t[2].xyz;
    lo[k] = (float4)(fmin(fmin(a, b), c), 0.0f);
    hi[k] = (float4)(fmax(fmax(a, b), c), 0.0f);
    float3 e1 = b - a, e2 = c - a, normal = cross(e1, e2);
    float length = sqrt(dot(normal, normal));
    __global float4 *f = frames + 4 * k;
    f[0] = (float4)(a, 0.0f);
    f[1] = (float4)(e1, 0.0f);
    f[2] = (float4)(e2, 0.0f);
    f[3] = (float4)(length > 0.0f ? normal / length : (float3)(0.0f), 0.0f);
}

/* The nodes' boxes (n - 1 nodes) made again for leaves of new boxes lo..hi (bvh_leaves),
 * the tree kept: every child follows its parent, so one work-item going from the last
 * node to the root finds each child's box made. A leaf's box grows by `pad`; a node's is
 * the union of its children's, grown already. */
__kernel void bvh_refit(__global float4 *nodes, int n, __global const float4 *lo,
                        __global const float4 *hi, float pad)
{
    if (get_global_id(0) != 0) return;
    for (int k = n - 2; k >= 0; --k) {
        __global float4 *record = nodes + 4 * k;
        for (int side = 0; side < 2; ++side) {
            int c = as_int(record[2 * side].w);
            float3 a, b;
            if (c < 0) {
                a = lo[~c].xyz - pad;
                b = hi[~c].xyz + pad;
            } else {
                __global const float4 *child = nodes + 4 * c;
                a = fmin(child[0].xyz, child[2].xyz);
                b = fmax(child[1].xyz, child[3].xyz);
            }
            record[2 * side] = (float4)(a, as_float(c));
            record[2 * side + 1] = (float4)(b, 0.0f);
        }
    }
}

/* Half the surface area of the box lo..hi. */
inline float half_area(float3 lo, float3 hi)
{
    float3 e = hi - lo;
    return e.x * e.y + e.y * e.z + e.z * e.x;
}

/* nearest[i]: of the clusters (boxes lo..hi, m of them in Morton order) within `radius`
 * places of cluster i, the one whose union with it has the least surface area; the lowest
 * index among equals (so the pair of least union and lowest indices choose each other). */
inline int nearest_cluster(__global const float4 *lo, __global const float4 *hi, int m,
                           int radius, int i)
{
    float3 a = lo[i].xyz, b = hi[i].xyz;
    float best = MAXFLOAT;
    int pick = i == 0 ? 1 : 0;
    for (int j = max(0, i - radius); j <= min(m - 1, i + radius); ++j) {
        if (j == i) continue;
        float area = half_area(fmin(a, lo[j].xyz), fmax(b, hi[j].xyz));
        if (area < best) {
            best = area;
            pick = j;
        }
    }
    return pick;
}

__kernel void ploc_nearest(__global const float4 *lo, __global const float4 *hi, int m,
                           int radius, __global int *nearest)
{
    int i = get_global_id(0);
    if (i < m) nearest[i] = nearest_cluster(lo, hi, m, radius, i);
}

/* Node `at`'s record in `nodes` (4 float4s): its children's boxes, each grown by `pad`, and
 * their indices (a node, or ~leaf) in the w of each lo. */
inline void node_record(__global float4 *nodes, int at, float4 lo_a, float4 hi_a, int id_a,
                        float4 lo_b, float4 hi_b, int id_b, float pad)
{
    __global float4 *record = nodes + 4 * at;
    record[0] = (float4)(lo_a.xyz - pad, as_float(id_a));
    record[1] = (float4)(hi_a.xyz + pad, 0.0f);
    record[2] = (float4)(lo_b.xyz - pad, as_float(id_b));
    record[3] = (float4)(hi_b.xyz + pad, 0.0f);
}

/* Cluster i of a round (volume_gi_addon/bvh.py, cluster) to its place `to` in the next:
 * as it was, or, where it made node `node` (>= 0; numbered from the last made, node 0 the
 * root) with the cluster j it chose, that node's record and the union of the two. `who`:
 * each cluster's node (or ~leaf) and the height of its tree. */
inline void move_cluster(__global const float4 *lo, __global const float4 *hi,
                         __global const int2 *who, int i, int j, int to, int node, float pad,
                         __global float4 *lo2, __global float4 *hi2, __global int2 *who2,
                         __global float4 *nodes)
{
    float4 a = lo[i], b = hi[i];
    int2 c = who[i];
    if (node >= 0) {
        node_record(nodes, node, a, b, c.x, lo[j], hi[j], who[j].x, pad);
        a = fmin(a, lo[j]);
        b = fmax(b, hi[j]);
        c = (int2)(node, 1 + max(c.y, who[j].y));
    }
    lo2[to] = a;
    hi2[to] = b;
    who2[to] = c;
}

/* One round's moves of its m clusters (boxes lo..hi, who): moves[i] = (place, node), the
 * place -1 for a cluster that joined the one before it (cluster). */
__kernel void ploc_merge(__global const float4 *lo, __global const float4 *hi,
                         __global const int2 *who, __global const int *nearest,
                         __global const int2 *moves, int m, float pad, __global float4 *lo2,
                         __global float4 *hi2, __global int2 *who2, __global float4 *nodes)
{
    int i = get_global_id(0);
    if (i >= m || moves[i].x < 0) return;
    move_cluster(lo, hi, who, i, nearest[i], moves[i].x, moves[i].y, pad, lo2, hi2, who2,
                 nodes);
}

/* Every round left, in one work-group, of the clustering of volume_gi_addon/bvh.py
 * (cluster): m clusters (boxes lo..hi and who, each buffer at least m long, with a second
 * set lo2, hi2, who2 to write each round's into) until one is left. Each round: every
 * cluster's nearest_cluster; one work-item walks them in order, giving each that stays its
 * next place and each pair that chose each other the next node (numbered down from
 * `next`); then the moves (move_cluster). `nearest`: m ints; `moves`: m int2s. */
__kernel void ploc_finish(__global float4 *lo, __global float4 *hi, __global int2 *who,
                          __global float4 *lo2, __global float4 *hi2, __global int2 *who2,
                          __global int *nearest, __global int2 *moves, int m, int radius,
                          int next, float pad, __global float4 *nodes)
{
    int lid = get_local_id(0), size = get_local_size(0);
    __local int left;  /* the clusters that stay after each round */
    __local int free_node;
    if (lid == 0) {
        left = m;
        free_node = next;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    int count = left;
    while (count > 1) {
        for (int i = lid; i < count; i += size)
            nearest[i] = nearest_cluster(lo, hi, count, radius, i);
        barrier(CLK_GLOBAL_MEM_FENCE);
        if (lid == 0) {
            int stay = 0, node = free_node;
            for (int i = 0; i < count; ++i) {
                int j = nearest[i];
                bool mutual = nearest[j] == i;
                moves[i] = mutual && j < i ? (int2)(-1, -1)
                                           : (int2)(stay++, mutual ? node-- : -1);
            }
            left = stay;
            free_node = node;
        }
        barrier(CLK_GLOBAL_MEM_FENCE | CLK_LOCAL_MEM_FENCE);
        for (int i = lid; i < count; i += size)
            if (moves[i].x >= 0)
                move_cluster(lo, hi, who, i, nearest[i], moves[i].x, moves[i].y, pad, lo2,
                             hi2, who2, nodes);
        barrier(CLK_GLOBAL_MEM_FENCE | CLK_LOCAL_MEM_FENCE);
        count = left;
        for (int i = lid; i < count; i += size) {
            lo[i] = lo2[i];
            hi[i] = hi2[i];
            who[i] = who2[i];
        }
        barrier(CLK_GLOBAL_MEM_FENCE);
    }
}
