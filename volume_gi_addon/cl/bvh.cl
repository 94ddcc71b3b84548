/* The splits of a linear BVH (Karras 2012; volume_gi_addon/bvh.py): one work-item per
 * internal node over the sorted, distinct 64-bit keys. */

/* delta(i, j): the leading bits keys i and j share, -1 where j lies outside. */
inline int common_prefix(__global const ulong *keys, int n, int i, int j)
{
    if (j < 0 || j >= n) return -1;
    return (int)clz(keys[i] ^ keys[j]);
}

/* out[i] = (left child, right child, first leaf, last leaf) of internal node i; a child
 * c >= 0 is internal node c, c < 0 the leaf ~c. */
__kernel void bvh_splits(__global const ulong *keys, int n, __global int4 *out)
{
    int i = get_global_id(0);
    if (i >= n - 1) return;
    int d = common_prefix(keys, n, i, i + 1) - common_prefix(keys, n, i, i - 1) >= 0 ? 1 : -1;
    int floor_bits = common_prefix(keys, n, i, i - d);
    int bound = 2;  /* the range's length is below it: doubled while the keys still share */
    while (common_prefix(keys, n, i, i + bound * d) > floor_bits) bound *= 2;
    int length = 0;
    for (int t = bound / 2; t > 0; t /= 2)
        if (common_prefix(keys, n, i, i + (length + t) * d) > floor_bits) length += t;
    int j = i + length * d;
    int node_bits = common_prefix(keys, n, i, j);
    int split = 0;  /* the last key sharing more than node_bits with key i */
    for (int div = 2;; div *= 2) {
        int t = (length + div - 1) / div;
        if (common_prefix(keys, n, i, i + (split + t) * d) > node_bits) split += t;
        if (t <= 1) break;
    }
    int gamma = i + split * d + min(d, 0);
    int first = min(i, j), last = max(i, j);
    out[i] = (int4)(first == gamma ? ~gamma : gamma, last == gamma + 1 ? ~(gamma + 1) : gamma + 1,
                    first, last);
}

/* nodes[4 i ..]: internal node i's children's boxes (lo, hi, lo, hi; each lo's w the child's
 * index as int bits), each the bounds of the triangle boxes (tri_lo, tri_hi, leaf order)
 * of its leaves grown by `pad` metres: a ray with a zero direction component starting on a
 * box's face would otherwise leave it as it enters, and miss the triangles in that face
 * (the triangle test allows BARY_EPS past their edges); splits: bvh_splits' output. */
__kernel void bvh_boxes(__global const int4 *splits, int n, __global const float4 *tri_lo,
                        __global const float4 *tri_hi, float pad, __global float4 *nodes)
{
    int i = get_global_id(0);
    if (i >= n - 1) return;
    int4 s = splits[i];
    int child[2] = {s.x, s.y};
    for (int side = 0; side < 2; ++side) {
        int c = child[side];
        int first = c < 0 ? ~c : splits[c].z, last = c < 0 ? ~c : splits[c].w;
        float3 lo = tri_lo[first].xyz, hi = tri_hi[first].xyz;
        for (int k = first + 1; k <= last; ++k) {
            lo = fmin(lo, tri_lo[k].xyz);
            hi = fmax(hi, tri_hi[k].xyz);
        }
        nodes[4 * i + 2 * side] = (float4)(lo - pad, as_float(c));
        nodes[4 * i + 2 * side + 1] = (float4)(hi + pad, 0.0f);
    }
}
