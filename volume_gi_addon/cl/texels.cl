// Texels of UV triangles and the margin around them (volume_gi_addon/texels.py).
//
// Corners are in texel units: texel (x, y) is the square [x, x+1] x [y, y+1]. A texel is
// touched by a triangle when its square's farthest corner is inside every edge; its score is
// the signed distance of its centre to the nearest edge line (positive inside). Each texel
// takes the touching triangle of highest score, ties to the lowest index.
//
// SCORE_SCALE: scores are kept as integers of 1/SCORE_SCALE texel for atomic_max.
// INSIDE_SCORE: an integer score above this is a centre inside the triangle, for the
// overlap count.

#define NO_SCORE (-2147483647 - 1)
#define NO_OWNER 2147483647

// One band of rows of one triangle's texel box: (triangle, x0, y0, x1, y1), inclusive.
// pass 0: raise each touched texel's best score and count the triangles holding its centre.
// pass 1: claim the texels whose best score is this triangle's (atomic_min on the index).
__kernel void texel_cover(__global const float *corners,  // T x (x0 y0 x1 y1 x2 y2)
                          __global const int *bands, int band_count, int width, int pass,
                          __global int *best, __global int *inside, __global int *owner)
{
    int b = get_global_id(0);
    if (b >= band_count)
        return;
    int tri = bands[5 * b];
    __global const float *c = corners + 6 * tri;
    float2 p[3] = {(float2)(c[0], c[1]), (float2)(c[2], c[3]), (float2)(c[4], c[5])};
    float area2 = (p[1].x - p[0].x) * (p[2].y - p[0].y) - (p[1].y - p[0].y) * (p[2].x - p[0].x);
    float sign = area2 < 0.0f ? -1.0f : 1.0f;
    float2 n[3];
    float inv_len[3], reach[3];
    for (int i = 0; i < 3; ++i) {
        float2 e = p[(i + 1) % 3] - p[i];
        n[i] = (float2)(-e.y, e.x) * sign;  // inward
        inv_len[i] = 1.0f / fmax(length(n[i]), 1e-30f);
        reach[i] = 0.5f * (fabs(n[i].x) + fabs(n[i].y));
    }
    for (int y = bands[5 * b + 2]; y <= bands[5 * b + 4]; ++y) {
        for (int x = bands[5 * b + 1]; x <= bands[5 * b + 3]; ++x) {
            float2 q = (float2)(x + 0.5f, y + 0.5f);
            float score = INFINITY;
            bool touches = true;
            for (int i = 0; i < 3; ++i) {
                float e = dot(n[i], q - p[i]);
                touches = touches && e + reach[i] >= 0.0f;
                score = fmin(score, e * inv_len[i]);
            }
            if (!touches)
                continue;
            int s = (int)floor(clamp(score, -1e6f, 1e6f) * SCORE_SCALE);
            int t = y * width + x;
            if (pass == 0) {
                atomic_max(best + t, s);
                if (s > INSIDE_SCORE)
                    atomic_inc(inside + t);
            } else if (s == best[t]) {
                atomic_min(owner + t, tri);
            }
        }
    }
}

// Barycentric weights of each listed texel's centre on its owner triangle, or of the
// triangle's point nearest the centre when the centre lies outside it.
__kernel void texel_weights(__global const float *corners, __global const int *texel,
                            __global const int *owner, int count, int width,
                            __global float *weights)  // count x 3
{
    int m = get_global_id(0);
    if (m >= count)
        return;
    int t = texel[m];
    __global const float *c = corners + 6 * owner[t];
    float2 a = (float2)(c[0], c[1]), b = (float2)(c[2], c[3]), d = (float2)(c[4], c[5]);
    float2 q = (float2)(t % width + 0.5f, t / width + 0.5f);
    float2 v0 = b - a, v1 = d - a;
    float den = v0.x * v1.y - v1.x * v0.y;
    float2 v2 = q - a;
    float w1 = (v2.x * v1.y - v1.x * v2.y) / den;
    float w2 = (v0.x * v2.y - v2.x * v0.y) / den;
    float w0 = 1.0f - w1 - w2;
    if (w0 < 0.0f || w1 < 0.0f || w2 < 0.0f) {  // the nearest point on the three edges
        float2 from[3] = {a, b, d};
        float best = INFINITY, ws[3] = {0.0f, 0.0f, 0.0f};
        for (int i = 0; i < 3; ++i) {
            float2 e = from[(i + 1) % 3] - from[i];
            float s = clamp(dot(q - from[i], e) / fmax(dot(e, e), 1e-30f), 0.0f, 1.0f);
            float2 gap = from[i] + s * e - q;
            float dist = dot(gap, gap);
            if (dist < best) {
                best = dist;
                ws[i] = 1.0f - s;
                ws[(i + 1) % 3] = s;
                ws[(i + 2) % 3] = 0.0f;
            }
        }
        w0 = ws[0];
        w1 = ws[1];
        w2 = ws[2];
    }
    weights[3 * m] = w0;
    weights[3 * m + 1] = w1;
    weights[3 * m + 2] = w2;
}

// One ring of the margin: an unfilled texel with filled 8-neighbours becomes their mean.
__kernel void texel_dilate(__global const float4 *rgba_in, __global const int *filled_in,
                           int width, int height, __global float4 *rgba_out,
                           __global int *filled_out)
{
    int t = get_global_id(0);
    if (t >= width * height)
        return;
    rgba_out[t] = rgba_in[t];
    filled_out[t] = filled_in[t];
    if (filled_in[t])
        return;
    int x = t % width, y = t / width, count = 0;
    float4 sum = (float4)(0.0f);
    for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
            int u = x + dx, v = y + dy;
            if ((dx || dy) && u >= 0 && u < width && v >= 0 && v < height &&
                filled_in[v * width + u]) {
                sum += rgba_in[v * width + u];
                ++count;
            }
        }
    }
    if (count) {
        rgba_out[t] = sum / (float)count;
        filled_out[t] = 1;
    }
}
