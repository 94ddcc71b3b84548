"""Which lights each part of the view volume sums: per screen tile and slice, the lights whose
cut-off sphere reaches it (the splat kernel's lists); and the lights grouped into clusters,
which the far field takes as single points when far enough (docs/design.md, View-aligned
irradiance volume)."""

import numpy as np

TILE = 8  # screen tile edge in voxels: a bin is one tile of one slice, a work-item one row of it
FAR_CLUSTERS = 512  # at most this many light clusters for the far field
FAR_KAPPA = 2.0  # a cluster is one point beyond kappa times its radius (and its cut-offs)


def tile_spans(records, radii, dims, tangents, w_near, dw, taps):
    """The rectangle of tiles each light's cut-off sphere reaches in each slice it reaches.

    records: (L, 4, 4) camera-space light records; radii: (L,) metres. dims = (nx, ny, nz);
    tangents = (tan half fov x, y); slice k lies at depth 1 / (w_near + k dw). With taps > 1
    a slice stands for the slab of depths one slice spacing around it. Returns, per
    (light, slice) pair in light-major order, (light (P,), slice (P,), first tile x (P,),
    first tile y (P,), tiles across (P,), tiles down (P,)), int64, counts 0 where none.
    """
    nx, ny, nz = dims
    tx, ty = tangents
    pos = records[:, 0, :3].astype(np.float64)
    xc, yc, zc = pos[:, 0:1], pos[:, 1:2], -pos[:, 2:3]  # (L, 1): depth positive in front
    k = np.arange(nz)[None, :]
    half = 0.5 * abs(dw) if taps > 1 else 0.0
    w0 = w_near + k * dw
    z_lo, z_hi = 1.0 / (w0 + half), 1.0 / np.maximum(w0 - half, 1e-12)  # slab's depth range
    gap = np.maximum(np.maximum(z_lo - zc, zc - z_hi), 0.0)  # (L, S) light to slab distance
    # Only the (light, slice) pairs the sphere reaches, in light-major order: with many
    # lights each reaches few slices, and the rest is work on these alone.
    li, sk = np.nonzero(gap < radii[:, None])
    gap = gap[li, sk]
    R = radii[li]
    rho = np.sqrt(np.maximum(R * R - gap * gap, 0.0))
    z_lo, z_hi = z_lo[0, sk], z_hi[0, sk]

    # The sphere's cross-section in a plane of depth z spans x in [xc - rho, xc + rho]; in
    # image coordinates u = x / (z tx), monotonic in 1/z, so the slab's ends bound it.
    def span(c, t, n):
        """First and last tile (first clipped at 0, last at the image's last tile; last <
        first when none) whose voxel centres, at continuous index (u + 1) n / 2 - 1/2, fall in
        the cross-section. An infinite radius spans the image (fmax/fmin also map NaN so)."""
        s_lo, s_hi = (0.5 * n / t) / z_lo, (0.5 * n / t) / z_hi
        off = 0.5 * n - 0.5
        with np.errstate(invalid='ignore', over='ignore'):
            a, b = c - rho, c + rho
            lo = np.minimum(a * s_lo, a * s_hi)
            hi = np.maximum(b * s_lo, b * s_hi)
            # floor(floor(x) / TILE) == floor(x / TILE) exactly (TILE a power of 2), and
            # true division is 5x faster than numpy's float floor division.
            lo += off
            lo *= 1.0 / TILE
            np.floor(lo, out=lo)
            hi += off
            np.ceil(hi, out=hi)
            hi *= 1.0 / TILE
            np.floor(hi, out=hi)
        return np.fmax(lo, 0.0), np.fmin(hi, -(-n // TILE) - 1.0)

    ix0, ix1 = span(xc[li, 0], tx, nx)
    iy0, iy1 = span(yc[li, 0], ty, ny)
    cx = np.maximum(ix1 - ix0 + 1, 0).astype(np.int64)
    cy = np.maximum(iy1 - iy0 + 1, 0).astype(np.int64)
    return li, sk, ix0.astype(np.int64), iy0.astype(np.int64), cx, cy


def bin_lights(records, radii, dims, tangents, w_near, dw, taps):
    """CSR lists of the lights whose cut-off sphere reaches each (tile, slice) bin.

    Arguments as tile_spans. Bins are TILE x TILE voxels of one slice, tile x fastest, then
    tile y, then slice. Returns (bin_start (bins+1,) int32, bin_lights (P,) int32,
    (tiles_x, tiles_y)).
    """
    nx, ny, nz = dims
    tiles_x, tiles_y = -(-nx // TILE), -(-ny // TILE)
    li, sk, ix0, iy0, cx, cy = tile_spans(records, radii, dims, tangents, w_near, dw, taps)
    total = int((cx * cy).sum())
    bins = tiles_x * tiles_y * nz
    if total == 0:
        return np.zeros(bins + 1, np.int32), np.zeros(1, np.int32), (tiles_x, tiles_y)
    # Expand each (light, slice) rectangle of tiles into its rows of tiles, then each row
    # into entries: a row is a run of consecutive bins, so an entry's bin is its own index
    # plus its row's (first bin - first entry). Entries keep the pair order (light, slice),
    # so each bin's lights come out in light order after the stable sort.
    first = ix0 + tiles_x * (iy0 + tiles_y * sk)
    rows = np.where(cx > 0, cy, 0)
    row_pair = np.repeat(np.arange(rows.size), rows)
    row_in_pair = np.arange(row_pair.size) - np.repeat(np.cumsum(rows) - rows, rows)
    row_width = cx[row_pair]
    row_shift = first[row_pair] + tiles_x * row_in_pair - (np.cumsum(row_width) - row_width)
    bin_id = (np.arange(total) + np.repeat(row_shift, row_width)).astype(np.int32)
    light = np.repeat(li[row_pair].astype(np.int32), row_width)
    # Fewer than 2^16 bins: a stable argsort of 16-bit keys is numpy's radix sort, O(P).
    order = np.argsort(bin_id.astype(np.uint16) if bins < 65536 else bin_id, kind='stable')
    start = np.zeros(bins + 1, np.int64)
    np.cumsum(np.bincount(bin_id, minlength=bins), out=start[1:])
    return start.astype(np.int32), light[order].astype(np.int32), (tiles_x, tiles_y)


def cluster_lights(records, radii):
    """Lights grouped into at most FAR_CLUSTERS cells of a uniform grid over their bounding
    box (cells about cubic), for the far field.

    records: (L, 4, 4) camera-space records; radii: (L,) cut-off radii (metres, finite).
    Returns (order (L,) light indices sorted by cluster, start (C+1,) int32 CSR, cluster
    records (C, 2, 4) float32: (intensity-weighted centroid xyz, near distance), (rgb / mean
    of the summed intensity, 0)). The near distance is rho + max(R_max, FAR_KAPPA rho), rho
    the cluster's radius about its centroid and R_max its largest cut-off radius: farther
    than that, every light of the cluster is past its cut-off and the cluster is within a
    quadrupole error ~ (rho / d)^2 of one point at its centroid.
    """
    pos = records[:, 0, :3].astype(np.float64)
    mean = np.maximum(records[:, 1, 3].astype(np.float64), 1e-30)
    n = len(pos)
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    ext = np.maximum(hi - lo, max(float((hi - lo).max()), 1e-6) * 1e-3)
    side = (np.prod(ext) / min(FAR_CLUSTERS, n)) ** (1 / 3)
    cells = np.maximum(np.floor(ext / side), 1).astype(np.int64)
    while np.prod(cells) > FAR_CLUSTERS:
        cells[np.argmax(cells)] -= 1
    idx = np.minimum(((pos - lo) / ext * cells).astype(np.int64), cells - 1)
    cid = idx[:, 0] + cells[0] * (idx[:, 1] + cells[1] * idx[:, 2])
    counts = np.bincount(cid, minlength=int(np.prod(cells)))
    used = counts > 0
    cid = (np.cumsum(used) - 1)[cid]
    counts = counts[used]
    k = len(counts)
    w = np.bincount(cid, mean, k)
    centroid = np.stack([np.bincount(cid, mean * pos[:, a], k) for a in range(3)], 1) / w[:, None]
    rgb = np.stack([np.bincount(cid, records[:, 1, a].astype(np.float64), k) for a in range(3)], 1)
    order = np.argsort(cid, kind='stable')
    start = np.zeros(k + 1, np.int64)
    np.cumsum(counts, out=start[1:])
    dist = np.linalg.norm(pos[order] - centroid[cid[order]], axis=1)
    rho = np.maximum.reduceat(dist, start[:-1])
    rmax = np.maximum.reduceat(np.asarray(radii, np.float64)[order], start[:-1])
    out = np.zeros((k, 2, 4), np.float32)
    out[:, 0, :3] = centroid
    out[:, 0, 3] = rho + np.maximum(rmax, FAR_KAPPA * rho)
    out[:, 1, :3] = rgb / w[:, None]
    return order, start.astype(np.int32), out
