/* Shared by every Volume GI kernel. Grids are x-fastest: index = x + nx*(y + ny*z);
 * voxel (i,j,k) has its centre at origin + (i+0.5, j+0.5, k+0.5) * h. */
#ifndef VOLUME_GI_COMMON_H
#define VOLUME_GI_COMMON_H

#define FAR_AWAY 1e30f

/* The frame of unit n (Duff et al. 2017): t, b with t x b = n. */
inline void frame_of(float3 n, float3 *t, float3 *b)
{
    float sgn = n.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (sgn + n.z), c = n.x * n.y * a;
    *t = (float3)(1.0f + sgn * n.x * n.x * a, sgn * c, -sgn * n.x);
    *b = (float3)(c, sgn + n.y * n.y * a, -n.y);
}

/* A well-mixed 32-bit hash (two multiply-xorshift rounds). */
inline uint mix_bits(uint x)
{
    x ^= x >> 16; x *= 0x7feb352du; x ^= x >> 15; x *= 0x846ca68bu; x ^= x >> 16;
    return x;
}

/* A well-mixed 32-bit hash of receiver r's index: the sky's rays and the traced slices'
 * light points turn by it, the same at any scale and whichever share of the receivers a
 * bake traces (a multiply by the golden ratio, then mix_bits). */
inline uint receiver_hash(int r)
{
    return mix_bits((uint)r * 0x9e3779b9u);
}

inline int voxel_index(int3 v, int4 dims) { return v.x + dims.x * (v.y + dims.y * v.z); }

inline float3 voxel_centre(int3 v, float4 origin_h)
{
    return origin_h.xyz + (convert_float3(v) + 0.5f) * origin_h.w;
}

/* Closest point of triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5):
 * Voronoi regions of vertices, then edges, then the face; exact, no square roots. */
inline float3 closest_on_triangle(float3 p, float3 a, float3 b, float3 c)
{
    float3 ab = b - a, ac = c - a, ap = p - a;
    float d1 = dot(ab, ap), d2 = dot(ac, ap);
    if (d1 <= 0.0f && d2 <= 0.0f) return a;
    float3 bp = p - b;
    float d3 = dot(ab, bp), d4 = dot(ac, bp);
    if (d3 >= 0.0f && d4 <= d3) return b;
    float vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0f && d1 >= 0.0f && d3 <= 0.0f) return a + ab * (d1 / (d1 - d3));
    float3 cp = p - c;
    float d5 = dot(ab, cp), d6 = dot(ac, cp);
    if (d6 >= 0.0f && d5 <= d6) return c;
    float vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0f && d2 >= 0.0f && d6 <= 0.0f) return a + ac * (d2 / (d2 - d6));
    float va = d3 * d6 - d5 * d4;
    if (va <= 0.0f && (d4 - d3) >= 0.0f && (d5 - d6) >= 0.0f)
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    float denom = 1.0f / (va + vb + vc);
    return a + ab * (vb * denom) + ac * (vc * denom);
}

inline float3 triangle_corner(__global const float *tris, int t, int corner)
{
    return vload3(3 * t + corner, tris);
}

#endif
