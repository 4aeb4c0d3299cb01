/* Compiled kernels of swarm.domain.geometry and swarm.domain.feasibility.
 *
 * Plain C over the CPython buffer protocol (no numpy headers): the Python side
 * passes C-contiguous float64 arrays and gets the result back as bytes.
 *
 * visibility(edges, px, py, r, arc_step) -> bytes of (n, 2) float64
 *     The angular interval sweep documented in geometry.py, step by step as the
 *     numpy version it replaced (same tolerances, same order of operations).
 *     The caller has already checked that (px, py) lies in free space.
 *
 * safe_points(ring, points, radius) -> bytes of (N,) uint8
 *     For one polygon ring ((n, 2), no closing vertex): which points lie inside
 *     it (even-odd rule) at a distance greater than radius from every edge,
 *     i.e. inside the polygon shrunk by radius.
 *
 * feasible(rings, offsets, candidates, radius, separation) -> bytes of (N,) uint8
 *     safe_points for every robot of every candidate, and the separation.
 *
 * union_area(rings, offsets) -> float
 *     The area of the union of simple polygons, by Green's theorem over the
 *     union's boundary: the pieces of each ring's edges that no other ring covers
 *     (see the comment above union_area). -1.0 if a ring crosses itself or a
 *     coordinate is not finite: the caller then takes the general (shapely) path.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define ANGLE_MERGE 1e-12
#define T_MIN 1e-12
#define PROBE 1e-9
#define TANGENT 1e-9
#define NBUCKETS 64

static const double PI = 3.14159265358979323846;

typedef struct {
    double x0, y0, x1, y1;
} Edge;

typedef struct {
    double ax, ay, sx, sy, num_t, slack_a, slack_b;
} EdgeGeo;

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* Even-odd point in polygon over a set of edges (every ring of the free space). */
static int inside_edges(const Edge *e, Py_ssize_t n, double x, double y) {
    int in = 0;
    for (Py_ssize_t k = 0; k < n; k++) {
        double ya = e[k].y0, yb = e[k].y1;
        if ((ya > y) != (yb > y)) {
            double xc = e[k].x0 + (y - ya) * (e[k].x1 - e[k].x0) / (yb - ya);
            if (x < xc) in = !in;
        }
    }
    return in;
}

/* numpy's float mod: the result takes the sign of the divisor. */
static double pymod(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0 && ((m < 0.0) != (b < 0.0))) m += b;
    return m;
}

static PyObject *visibility(PyObject *self, PyObject *args) {
    Py_buffer buf;
    double px, py, r, arc_step;
    if (!PyArg_ParseTuple(args, "y*dddd", &buf, &px, &py, &r, &arc_step)) return NULL;
    const Edge *all = (const Edge *)buf.buf;
    Py_ssize_t n_all = buf.len / (Py_ssize_t)sizeof(Edge);
    PyObject *result = NULL;
    Edge *edges = NULL;
    EdgeGeo *geo = NULL;
    Py_ssize_t *bstart = NULL, *bedges = NULL, *bfill = NULL, *span_lo = NULL, *span_n = NULL;
    double *crit = NULL, *lo = NULL, *hi = NULL, *t = NULL, *out = NULL;
    Py_ssize_t *idx = NULL;
    unsigned char *on_edge = NULL, *arc = NULL;

    /* Only edges that come within range can matter. */
    edges = malloc((n_all > 0 ? n_all : 1) * sizeof(Edge));
    if (!edges) goto nomem;
    Py_ssize_t E = 0;
    double near_min = INFINITY;
    for (Py_ssize_t k = 0; k < n_all; k++) {
        double ax = all[k].x0 - px, ay = all[k].y0 - py;
        double sx = all[k].x1 - all[k].x0, sy = all[k].y1 - all[k].y0;
        double ss = sx * sx + sy * sy;
        double u = clip(-(ax * sx + ay * sy) / (ss > 0 ? ss : 1.0), 0.0, 1.0);
        double nx = ax + u * sx, ny = ay + u * sy;
        double d2 = nx * nx + ny * ny;
        if (d2 < r * r) {
            edges[E++] = all[k];
            if (d2 < near_min) near_min = d2;
        }
    }

    if (E == 0) {
        Py_ssize_t n = (Py_ssize_t)ceil(2.0 * PI / arc_step);
        if (n < 3) n = 3;
        out = malloc(2 * n * sizeof(double));
        if (!out) goto nomem;
        double step = 2.0 * PI / (double)n;
        for (Py_ssize_t k = 0; k < n; k++) {
            double th = (double)k * step;
            out[2 * k] = px + r * cos(th);
            out[2 * k + 1] = py + r * sin(th);
        }
        result = PyBytes_FromStringAndSize((const char *)out, 2 * n * sizeof(double));
        goto done;
    }

    /* Per edge in range, what the circle crossings and every ray test need: its start and
     * direction from the robot and the slacks at its two ends. */
    geo = malloc(E * sizeof(EdgeGeo));
    if (!geo) goto nomem;
    for (Py_ssize_t k = 0; k < E; k++) {
        EdgeGeo *g = &geo[k];
        g->ax = edges[k].x0 - px;
        g->ay = edges[k].y0 - py;
        g->sx = edges[k].x1 - edges[k].x0;
        g->sy = edges[k].y1 - edges[k].y0;
        g->num_t = g->ax * g->sy - g->ay * g->sx;
        g->slack_a = ANGLE_MERGE * hypot(g->ax, g->ay);
        g->slack_b = ANGLE_MERGE * hypot(g->ax + g->sx, g->ay + g->sy);
    }

    /* Critical directions: endpoints in range (or exactly on the circle, or however
     * close to the robot), the crossings of edges with the range circle, and -pi. */
    crit = malloc((4 * E + 1) * sizeof(double));
    if (!crit) goto nomem;
    Py_ssize_t C = 0;
    for (Py_ssize_t k = 0; k < E; k++) {
        double ends[4] = {edges[k].x0 - px, edges[k].y0 - py, edges[k].x1 - px, edges[k].y1 - py};
        for (int j = 0; j < 2; j++) {
            double dx = ends[2 * j], dy = ends[2 * j + 1];
            double d2 = dx * dx + dy * dy;
            if (d2 < r * r * (1.0 + 1e-9) && d2 > 0.0) crit[C++] = atan2(dy, dx);
        }
    }
    for (Py_ssize_t k = 0; k < E; k++) {
        double ax = geo[k].ax, ay = geo[k].ay, sx = geo[k].sx, sy = geo[k].sy;
        double qa = sx * sx + sy * sy;
        double qb = 2.0 * (ax * sx + ay * sy);
        double qc = (ax * ax + ay * ay) - r * r;
        double disc = qb * qb - 4.0 * qa * qc;
        if (!(disc > 0.0 && qa > 0.0)) continue;
        double sq = sqrt(disc);
        /* Numerically stable roots of qa*u^2 + qb*u + qc = 0. */
        double q = -0.5 * (qb + copysign(sq, qb));
        double u1 = q / qa;
        double u2 = q != 0.0 ? qc / q : -qb / qa - u1;
        double us[2] = {u1, u2};
        for (int j = 0; j < 2; j++) {
            if (us[j] >= 0.0 && us[j] <= 1.0) crit[C++] = atan2(ay + us[j] * sy, ax + us[j] * sx);
        }
    }
    crit[C++] = -PI;
    for (Py_ssize_t k = 0; k < C; k++) crit[k] = pymod(crit[k] + PI, 2.0 * PI) - PI; /* wrap into [-pi, pi) */
    qsort(crit, C, sizeof(double), cmp_double);
    /* Merge directions closer than ANGLE_MERGE to the one sorted before them. */
    Py_ssize_t K = 0;
    double prev = 0.0;
    for (Py_ssize_t k = 0; k < C; k++) {
        double c = crit[k];
        if (k == 0 || c - prev > ANGLE_MERGE) crit[K++] = c;
        prev = c;
    }

    lo = malloc(K * sizeof(double));
    hi = malloc(K * sizeof(double));
    t = malloc(K * sizeof(double));
    idx = malloc(K * sizeof(Py_ssize_t));
    on_edge = calloc(K, 1);
    arc = calloc(K, 1);
    if (!lo || !hi || !t || !idx || !on_edge || !arc) goto nomem;
    Py_ssize_t I = 0;
    for (Py_ssize_t k = 0; k < K; k++) {
        double l = crit[k], h = k + 1 < K ? crit[k + 1] : crit[0] + 2.0 * PI;
        if (h - l > ANGLE_MERGE) {
            lo[I] = l;
            hi[I] = h;
            I++;
        }
    }

    /* Angular buckets: each edge is listed in the buckets its angular span (as seen from
     * the robot) touches, padded by a whole bucket on each side, so a ray is tested only
     * against the edges of its bucket. An edge outside a ray's bucket cannot pass the ray
     * test (it passes only within about 1e-12 rad of the span, or, for a ray nearly
     * parallel to the edge, for an edge whose span is a sliver in that same direction),
     * and each bucket lists its edges in index order, so the first edge hit is the one a
     * test against every edge finds. Spans close to pi (the robot almost on the edge's
     * line) are listed everywhere. */
    const double bw = 2.0 * PI / NBUCKETS;
    bstart = calloc(NBUCKETS + 1, sizeof(Py_ssize_t));
    span_lo = malloc(E * sizeof(Py_ssize_t));
    span_n = malloc(E * sizeof(Py_ssize_t));
    if (!bstart || !span_lo || !span_n) goto nomem;
    for (Py_ssize_t k = 0; k < E; k++) {
        const EdgeGeo *g = &geo[k];
        double a0 = atan2(g->ay, g->ax), a1 = atan2(g->ay + g->sy, g->ax + g->sx);
        double d = pymod(a1 - a0 + PI, 2.0 * PI) - PI; /* signed sweep from a0 to a1, in [-pi, pi) */
        if (!(fabs(d) < PI - 0.25) || !isfinite(d)) {
            span_lo[k] = 0;
            span_n[k] = NBUCKETS;
        } else {
            double from = (d >= 0 ? a0 : a0 + d) - bw, to = (d >= 0 ? a0 + d : a0) + bw;
            Py_ssize_t b0 = (Py_ssize_t)floor((from + PI) / bw), b1 = (Py_ssize_t)floor((to + PI) / bw);
            span_n[k] = b1 - b0 + 1 < NBUCKETS ? b1 - b0 + 1 : NBUCKETS;
            span_lo[k] = ((b0 % NBUCKETS) + NBUCKETS) % NBUCKETS;
        }
        for (Py_ssize_t j = 0; j < span_n[k]; j++) bstart[(span_lo[k] + j) % NBUCKETS + 1]++;
    }
    for (Py_ssize_t b = 0; b < NBUCKETS; b++) bstart[b + 1] += bstart[b];
    bedges = malloc((bstart[NBUCKETS] > 0 ? bstart[NBUCKETS] : 1) * sizeof(Py_ssize_t));
    bfill = calloc(NBUCKETS, sizeof(Py_ssize_t));
    if (!bedges || !bfill) goto nomem;
    for (Py_ssize_t k = 0; k < E; k++) { /* in index order: each bucket's list is sorted */
        for (Py_ssize_t j = 0; j < span_n[k]; j++) {
            Py_ssize_t b = (span_lo[k] + j) % NBUCKETS;
            bedges[bstart[b] + bfill[b]++] = k;
        }
    }

    /* One ray at the middle of each interval: the first edge it meets. */
    double reach = PROBE * (r > 1.0 ? r : 1.0);
    double near_lim = 1e3 * reach;
    int check_edge = near_min < near_lim * near_lim; /* a robot standing on an edge or corner */
    for (Py_ssize_t i = 0; i < I; i++) {
        double mid = 0.5 * (lo[i] + hi[i]);
        double dx = cos(mid), dy = sin(mid);
        double best = INFINITY;
        Py_ssize_t bi = -1;
        double wrapped = mid >= PI ? mid - 2.0 * PI : mid;
        Py_ssize_t b = (Py_ssize_t)floor((wrapped + PI) / bw);
        b = b < 0 ? 0 : (b >= NBUCKETS ? NBUCKETS - 1 : b);
        for (Py_ssize_t q = bstart[b]; q < bstart[b + 1]; q++) {
            Py_ssize_t k = bedges[q];
            const EdgeGeo *g = &geo[k];
            double den = dx * g->sy - dy * g->sx;
            double abs_den = fabs(den);
            /* u * |den| compared, without dividing, with a slack of ANGLE_MERGE as seen
             * from the robot, so a ray through a shared vertex cannot slip between its
             * two edges; the division only for the few edges the ray crosses. */
            double num_u = g->ax * dy - g->ay * dx;
            double u_den = den > 0 ? num_u : -num_u;
            if (!(abs_den > 1e-15) || !(u_den >= -g->slack_a) || !(u_den <= abs_den + g->slack_b)) continue;
            double tt = g->num_t / den;
            if (tt > T_MIN && tt < best) {
                best = tt;
                bi = k;
            }
        }
        t[i] = best;
        idx[i] = bi;
        if (check_edge) {
            /* A ray that meets an edge before the probe starts into free space. */
            on_edge[i] = !inside_edges(all, n_all, px + reach * dx, py + reach * dy) && best > reach;
        }
        /* A hit within TANGENT of r counts as nothing in range (see geometry.py). */
        arc[i] = !on_edge[i] && best >= r * (1.0 - TANGENT);
    }

    Py_ssize_t total = 0;
    for (Py_ssize_t i = 0; i < I; i++) {
        total += on_edge[i] ? 1 : (arc[i] ? (Py_ssize_t)ceil((hi[i] - lo[i]) / arc_step) + 1 : 2);
    }
    out = malloc(2 * (total > 0 ? total : 1) * sizeof(double));
    if (!out) goto nomem;
    Py_ssize_t n = 0;
    for (Py_ssize_t i = 0; i < I; i++) {
        Py_ssize_t count = on_edge[i] ? 1 : (arc[i] ? (Py_ssize_t)ceil((hi[i] - lo[i]) / arc_step) + 1 : 2);
        double denom = (double)(count - 1 > 1 ? count - 1 : 1);
        const Edge *e = &edges[idx[i] > 0 ? idx[i] : 0];
        double ddx = e->x1 - e->x0, ddy = e->y1 - e->y0;
        double wx = e->x0 - px, wy = e->y0 - py;
        double dd = ddx * ddx + ddy * ddy;
        for (Py_ssize_t j = 0; j < count; j++) {
            double theta = lo[i] + ((hi[i] - lo[i]) * (double)j) / denom;
            double rx = cos(theta), ry = sin(theta);
            double x, y;
            if (on_edge[i]) {
                x = px + 0.0 * rx;
                y = py + 0.0 * ry;
            } else if (arc[i]) {
                x = px + r * rx;
                y = py + r * ry;
            } else {
                double den = rx * ddy - ry * ddx;
                double along = fabs(den) > 1e-15 ? (wx * ddy - wy * ddx) / den : t[i];
                double radius = clip(along, 0.0, r);
                x = px + radius * rx;
                y = py + radius * ry;
                if (along < r) {
                    /* A bounding ray nearly parallel to its edge meets the edge's line a
                     * rounding error beyond the vertex: clamp the point onto the segment. */
                    double v = clip(((x - e->x0) * ddx + (y - e->y0) * ddy) / (dd > 0 ? dd : 1.0), 0.0, 1.0);
                    x = e->x0 + v * ddx;
                    y = e->y0 + v * ddy;
                }
            }
            out[2 * n] = x;
            out[2 * n + 1] = y;
            n++;
        }
    }
    /* Drop consecutive duplicates (shared interval endpoints), the ring closing. */
    Py_ssize_t m = 0;
    for (Py_ssize_t k = 0; k < n; k++) {
        Py_ssize_t nx = k + 1 < n ? k + 1 : 0;
        double sx = out[2 * nx] - out[2 * k], sy = out[2 * nx + 1] - out[2 * k + 1];
        if (sx * sx + sy * sy > 1e-24) {
            out[2 * m] = out[2 * k];
            out[2 * m + 1] = out[2 * k + 1];
            m++;
        }
    }
    result = PyBytes_FromStringAndSize((const char *)out, 2 * m * sizeof(double));
    goto done;

nomem:
    PyErr_NoMemory();
done:
    free(edges);
    free(geo);
    free(bstart);
    free(bedges);
    free(bfill);
    free(span_lo);
    free(span_n);
    free(crit);
    free(lo);
    free(hi);
    free(t);
    free(idx);
    free(on_edge);
    free(arc);
    free(out);
    PyBuffer_Release(&buf);
    return result;
}

static double seg_dist2(double x, double y, double x0, double y0, double x1, double y1) {
    double sx = x1 - x0, sy = y1 - y0, ax = x - x0, ay = y - y0;
    double ss = sx * sx + sy * sy;
    double u = clip((ax * sx + ay * sy) / (ss > 0 ? ss : 1.0), 0.0, 1.0);
    double dx = ax - u * sx, dy = ay - u * sy;
    return dx * dx + dy * dy;
}

/* One ring prepared for safe-point queries: its edges in horizontal slabs, built on
 * the first query, so that a point is tested only against the edges that can cross
 * its horizontal line (inside, even-odd) or come within the radius of it. */
typedef struct {
    const double *v;
    Py_ssize_t nv;
    double y0, y1, sy;
    int nslab, queries;
    Py_ssize_t *slab_start, *slab_edges; /* edge k: vertex k to vertex k + 1 */
} Ring;

static void ring_init(Ring *g, const double *v, Py_ssize_t nv) {
    memset(g, 0, sizeof(Ring));
    g->v = v;
    g->nv = nv;
}

static void ring_free(Ring *g) {
    free(g->slab_start);
    free(g->slab_edges);
    g->slab_start = g->slab_edges = NULL;
}

static int ring_slab(const Ring *g, double y) {
    double s = (y - g->y0) / g->sy;
    return s < 0.0 ? 0 : (s >= (double)g->nslab ? g->nslab - 1 : (int)s);
}

static int ring_build(Ring *g) {
    const double *v = g->v;
    g->y0 = g->y1 = v[1];
    for (Py_ssize_t k = 1; k < g->nv; k++) {
        g->y0 = v[2 * k + 1] < g->y0 ? v[2 * k + 1] : g->y0;
        g->y1 = v[2 * k + 1] > g->y1 ? v[2 * k + 1] : g->y1;
    }
    g->nslab = (int)(g->nv / 4 > 1 ? (g->nv / 4 < 4096 ? g->nv / 4 : 4096) : 1);
    g->sy = (g->y1 - g->y0) / g->nslab;
    if (!(g->sy > 0.0) || !isfinite(g->sy)) {
        g->nslab = 1;
        g->sy = 1.0;
    }
    g->slab_start = calloc((size_t)g->nslab + 1, sizeof(Py_ssize_t));
    Py_ssize_t *fill = calloc((size_t)g->nslab, sizeof(Py_ssize_t));
    if (!g->slab_start || !fill) {
        free(fill);
        return -1;
    }
    for (int pass = 0; pass < 2; pass++) {
        if (pass == 1) {
            for (int s = 0; s < g->nslab; s++) g->slab_start[s + 1] += g->slab_start[s];
            g->slab_edges = malloc((size_t)(g->slab_start[g->nslab] > 0 ? g->slab_start[g->nslab] : 1) * sizeof(Py_ssize_t));
            if (!g->slab_edges) {
                free(fill);
                return -1;
            }
        }
        for (Py_ssize_t k = 0; k < g->nv; k++) {
            Py_ssize_t k1 = k + 1 < g->nv ? k + 1 : 0;
            double ya = v[2 * k + 1], yb = v[2 * k1 + 1];
            int s0 = ring_slab(g, ya < yb ? ya : yb), s1 = ring_slab(g, ya < yb ? yb : ya);
            for (int s = s0; s <= s1; s++) {
                if (pass == 0)
                    g->slab_start[s + 1]++;
                else
                    g->slab_edges[g->slab_start[s] + fill[s]++] = k;
            }
        }
    }
    free(fill);
    return 0;
}

/* ring_safe over every edge, for the first few queries of a ring (building its slabs
 * costs a few of them). */
static int ring_safe_all(const Ring *g, double x, double y, double radius) {
    const double *v = g->v;
    double r2 = radius * radius;
    int in = 0;
    for (Py_ssize_t k = 0; k < g->nv; k++) {
        Py_ssize_t k1 = k + 1 < g->nv ? k + 1 : 0;
        double x0 = v[2 * k], y0 = v[2 * k + 1], x1 = v[2 * k1], y1 = v[2 * k1 + 1];
        if ((y0 > y) != (y1 > y) && x < x0 + (y - y0) * (x1 - x0) / (y1 - y0)) in = !in;
        if (seg_dist2(x, y, x0, y0, x1, y1) <= r2) return 0;
    }
    return in;
}

#define SLAB_AFTER 3

/* Inside the ring (even-odd) and farther than radius from each of its edges: 1, else
 * 0; -1 out of memory. The same tests, edge by edge, as over every edge. */
static int ring_safe(Ring *g, double x, double y, double radius) {
    if (g->nv < 3) return 0;
    if (!g->slab_start && ++g->queries <= SLAB_AFTER) return ring_safe_all(g, x, y, radius);
    if (!g->slab_start && ring_build(g) < 0) return -1;
    if (!(y >= g->y0 && y <= g->y1)) return 0; /* no edge crosses its line: outside */
    const double *v = g->v;
    const Py_ssize_t nv = g->nv;
    int in = 0, s = ring_slab(g, y);
    for (Py_ssize_t q = g->slab_start[s]; q < g->slab_start[s + 1]; q++) {
        Py_ssize_t k = g->slab_edges[q], k1 = k + 1 < nv ? k + 1 : 0;
        double x0 = v[2 * k], y0 = v[2 * k + 1], x1 = v[2 * k1], y1 = v[2 * k1 + 1];
        if ((y0 > y) != (y1 > y) && x < x0 + (y - y0) * (x1 - x0) / (y1 - y0)) in = !in;
    }
    if (!in) return 0;
    /* Slightly generous (1e-9 m), so that rounding never skips an edge within the radius. */
    double pad = radius + 1e-9, r2 = radius * radius;
    int s0 = ring_slab(g, y - pad), s1 = ring_slab(g, y + pad);
    for (int t = s0; t <= s1; t++) {
        for (Py_ssize_t q = g->slab_start[t]; q < g->slab_start[t + 1]; q++) {
            Py_ssize_t k = g->slab_edges[q], k1 = k + 1 < nv ? k + 1 : 0;
            double x0 = v[2 * k], y0 = v[2 * k + 1], x1 = v[2 * k1], y1 = v[2 * k1 + 1];
            if ((x0 < x1 ? x0 : x1) > x + pad || (x0 < x1 ? x1 : x0) < x - pad) continue;
            if (seg_dist2(x, y, x0, y0, x1, y1) <= r2) return 0;
        }
    }
    return 1;
}

static PyObject *safe_points(PyObject *self, PyObject *args) {
    Py_buffer ring, pts;
    double radius;
    if (!PyArg_ParseTuple(args, "y*y*d", &ring, &pts, &radius)) return NULL;
    const double *p = (const double *)pts.buf;
    Py_ssize_t np_ = pts.len / (Py_ssize_t)(2 * sizeof(double));
    Ring g;
    ring_init(&g, (const double *)ring.buf, ring.len / (Py_ssize_t)(2 * sizeof(double)));
    PyObject *result = PyBytes_FromStringAndSize(NULL, np_);
    if (result) {
        unsigned char *ok = (unsigned char *)PyBytes_AS_STRING(result);
        for (Py_ssize_t i = 0; i < np_; i++) {
            int safe = ring_safe(&g, p[2 * i], p[2 * i + 1], radius);
            if (safe < 0) {
                Py_CLEAR(result);
                PyErr_NoMemory();
                break;
            }
            ok[i] = (unsigned char)safe;
        }
    }
    ring_free(&g);
    PyBuffer_Release(&ring);
    PyBuffer_Release(&pts);
    return result;
}

/* feasible(rings, offsets, candidates, radius, separation) -> bytes of (N,) uint8
 * rings: every robot's ring, concatenated ((V, 2) float64); offsets: (M + 1,) int64,
 * robot i's ring is rows offsets[i]..offsets[i+1]; candidates: (N, M, 2) float64.
 * A candidate is feasible if each robot's position is safe for that robot and no two
 * robots are closer than separation. */
static PyObject *feasible(PyObject *self, PyObject *args) {
    Py_buffer rb, ob, cb;
    double radius, separation;
    if (!PyArg_ParseTuple(args, "y*y*y*dd", &rb, &ob, &cb, &radius, &separation)) return NULL;
    const double *rings = (const double *)rb.buf;
    const long long *off = (const long long *)ob.buf;
    const double *c = (const double *)cb.buf;
    Py_ssize_t M = ob.len / (Py_ssize_t)sizeof(long long) - 1;
    PyObject *result = NULL;
    Ring *g = NULL;
    if (M < 1 || cb.len % (Py_ssize_t)(2 * M * sizeof(double)) != 0) {
        PyErr_SetString(PyExc_ValueError, "feasible: candidates are not (N, M, 2) for the M rings given");
        goto done;
    }
    Py_ssize_t N = cb.len / (Py_ssize_t)(2 * M * sizeof(double));
    g = calloc(M, sizeof(Ring));
    if (!g) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t i = 0; i < M; i++) ring_init(&g[i], rings + 2 * off[i], off[i + 1] - off[i]);
    result = PyBytes_FromStringAndSize(NULL, N);
    if (!result) goto done;
    unsigned char *ok = (unsigned char *)PyBytes_AS_STRING(result);
    double sep2 = separation * separation;
    for (Py_ssize_t n = 0; n < N; n++) {
        const double *x = c + 2 * M * n;
        int good = 1;
        for (Py_ssize_t i = 0; i < M && good == 1; i++) good = ring_safe(&g[i], x[2 * i], x[2 * i + 1], radius);
        if (good < 0) {
            Py_CLEAR(result);
            PyErr_NoMemory();
            goto done;
        }
        for (Py_ssize_t i = 0; i < M && good; i++) {
            for (Py_ssize_t j = i + 1; j < M; j++) {
                double dx = x[2 * i] - x[2 * j], dy = x[2 * i + 1] - x[2 * j + 1];
                if (!(dx * dx + dy * dy >= sep2)) {
                    good = 0;
                    break;
                }
            }
        }
        ok[n] = (unsigned char)good;
    }
done:
    if (g) {
        for (Py_ssize_t i = 0; i < M; i++) ring_free(&g[i]);
        free(g);
    }
    PyBuffer_Release(&rb);
    PyBuffer_Release(&ob);
    PyBuffer_Release(&cb);
    return result;
}

/* ---------------------------------------------------------------------------
 * union_area(rings, offsets) -> float
 *
 * Green's theorem: the area of a region is the integral of (x dy - y dx) / 2 over
 * its boundary, counter-clockwise. The union's boundary is made of the pieces of
 * the rings' edges that lie inside no other ring, so for every edge A->B of every
 * ring (each ring taken counter-clockwise):
 *   1. the points where another ring's boundary meets A-B split it into pieces
 *      (found through a uniform grid of every edge);
 *   2. each piece is covered or not, as its midpoint is inside another ring or
 *      not (even-odd, through that ring's horizontal slabs);
 *   3. an uncovered piece [t0, t1] adds (t1 - t0) * cross(A, B) / 2.
 * Boundaries that run together (two robots seeing the same wall) are decided by
 * rule, not by a point test on the boundary: where edges of rings i and j overlap
 * within UNION_EPS in the same direction, the piece counts for the lower index
 * only; in opposite directions (rings on either side) it counts for both, and the
 * two cancel. Coordinates are taken relative to the middle of all the rings'
 * bounding box. Rings of fewer than three distinct vertices or no area are
 * skipped: they cover nothing.
 * ------------------------------------------------------------------------- */

#define UNION_EPS 1e-9
#define STAR_TOL 1e-12
#define PATH 8 /* edges taken at once where no other boundary is near */
#define MIN2(a, b) ((a) < (b) ? (a) : (b))
#define MAX2(a, b) ((a) > (b) ? (a) : (b))

typedef struct {
    double ax, ay, bx, by; /* counter-clockwise, relative to the origin */
    int poly;
} UEdge;

typedef struct {
    double x0, y0, x1, y1;
} Box;

typedef struct {
    int ix0, ix1, iy0, iy1;
} Cells;

typedef struct {
    Py_ssize_t e0, e1; /* its edges: ue[e0..e1) */
    int star;          /* star-shaped about its centre, so it cannot cross itself */
    int nslab;         /* its horizontal slabs, built on the first point test */
    double sy;
    Py_ssize_t *slab_start, *slab_edges;
} UPoly;

typedef struct {
    double lo, hi;
    Py_ssize_t poly;
    int same;
} Overlap;

typedef struct {
    const UEdge *ue;
    UPoly *up;
    const Box *pbox;
    Py_ssize_t *cell_start, *cell_edges, *cand_start, *cand, *near;
    int *cell_poly;  /* the ring of each edge in cell_edges */
    int *cell_owner; /* the one ring whose edges a cell holds; -1 if several */
    Py_ssize_t *met;   /* per edge: 1 + the edge whose breakpoints last looked at it */
    Py_ssize_t *along; /* per ring: the piece (a count) for which an overlap with it holds */
    Py_ssize_t piece;
    int nx, ny;
    double h, cx0, cy0;
} Union;

/* Scratch memory for union_area, kept from call to call: a fresh few megabytes on
 * every call cost as much in page faults as the work itself. The GIL guards it. */
typedef struct Chunk {
    struct Chunk *next;
    size_t cap, used;
} Chunk;
static Chunk *pool = NULL;
static size_t pool_asked = 0;

static void pool_reset(void) {
    if (pool && !pool->next && pool->cap >= pool_asked) {
        pool->used = 0;
    } else {
        while (pool) {
            Chunk *n = pool->next;
            free(pool);
            pool = n;
        }
        size_t cap = pool_asked > ((size_t)1 << 20) ? pool_asked : ((size_t)1 << 20);
        pool = malloc(sizeof(Chunk) + cap);
        if (pool) *pool = (Chunk){NULL, cap, 0};
    }
    pool_asked = 0;
}

static void *pool_alloc(size_t n, int zero) {
    n = (n + 15) & ~(size_t)15;
    pool_asked += n;
    if (!pool || pool->used + n > pool->cap) {
        size_t cap = n > ((size_t)1 << 20) ? n : ((size_t)1 << 20);
        Chunk *c = malloc(sizeof(Chunk) + cap);
        if (!c) return NULL;
        *c = (Chunk){pool, cap, 0};
        pool = c;
    }
    char *p = (char *)(pool + 1) + pool->used;
    pool->used += n;
    if (zero) memset(p, 0, n);
    return p;
}

static int grow(void **buf, Py_ssize_t *cap, Py_ssize_t need, size_t size) {
    if (need <= *cap) return 0;
    Py_ssize_t c = *cap ? *cap : 16;
    while (c < need) c *= 2;
    void *p = realloc(*buf, (size_t)c * size);
    if (!p) return -1;
    *buf = p;
    *cap = c;
    return 0;
}

static int slabs_build(UPoly *p, const UEdge *ue, const Box *b) {
    Py_ssize_t n = p->e1 - p->e0;
    p->nslab = (int)(n / 4 > 1 ? (n / 4 < 4096 ? n / 4 : 4096) : 1);
    p->sy = (b->y1 - b->y0) / p->nslab;
    if (!(p->sy > 0.0)) {
        p->nslab = 1;
        p->sy = 1.0;
    }
    p->slab_start = pool_alloc(((size_t)p->nslab + 1) * sizeof(Py_ssize_t), 1);
    if (!p->slab_start) return -1;
    Py_ssize_t *fill = NULL;
    for (int pass = 0; pass < 2; pass++) {
        if (pass == 1) {
            for (int s = 0; s < p->nslab; s++) p->slab_start[s + 1] += p->slab_start[s];
            p->slab_edges = pool_alloc((size_t)MAX2(p->slab_start[p->nslab], 1) * sizeof(Py_ssize_t), 0);
            fill = pool_alloc((size_t)p->nslab * sizeof(Py_ssize_t), 1);
            if (!p->slab_edges || !fill) return -1;
        }
        for (Py_ssize_t k = p->e0; k < p->e1; k++) {
            int s0 = (int)((MIN2(ue[k].ay, ue[k].by) - b->y0) / p->sy), s1 = (int)((MAX2(ue[k].ay, ue[k].by) - b->y0) / p->sy);
            s0 = s0 < 0 ? 0 : (s0 >= p->nslab ? p->nslab - 1 : s0);
            s1 = s1 < 0 ? 0 : (s1 >= p->nslab ? p->nslab - 1 : s1);
            for (int s = s0; s <= s1; s++) {
                if (pass == 0)
                    p->slab_start[s + 1]++;
                else
                    p->slab_edges[p->slab_start[s] + fill[s]++] = k;
            }
        }
    }
    return 0;
}

/* Even-odd point in ring j; -1 out of memory. */
static int ring_inside(Union *u, Py_ssize_t j, double x, double y) {
    const Box *b = &u->pbox[j];
    if (y < b->y0 || y > b->y1 || x < b->x0 || x > b->x1) return 0;
    UPoly *p = &u->up[j];
    if (!p->slab_start && slabs_build(p, u->ue, b) < 0) return -1;
    int s = (int)((y - b->y0) / p->sy);
    s = s < 0 ? 0 : (s >= p->nslab ? p->nslab - 1 : s);
    int in = 0;
    for (Py_ssize_t k = p->slab_start[s]; k < p->slab_start[s + 1]; k++) {
        const UEdge *e = &u->ue[p->slab_edges[k]];
        if ((e->ay > y) != (e->by > y) && x < e->ax + (y - e->ay) * (e->bx - e->ax) / (e->by - e->ay)) in = !in;
    }
    return in;
}

/* Which ring near edge k other than its own has the edge's point at parameter t
 * inside it: its index, -1 if none, -2 out of memory. Where the edge runs along
 * ring j's boundary (an overlap), the rule decides instead of a point test. */
static Py_ssize_t covered_at(Union *u, Py_ssize_t nn, int i, double x, double y, double t, const Overlap *ov, Py_ssize_t nov, Py_ssize_t hint) {
    Py_ssize_t piece = ++u->piece;
    for (Py_ssize_t o = 0; o < nov; o++) { /* the overlaps that hold here, once for all rings */
        if (ov[o].lo <= t && t <= ov[o].hi) {
            if (ov[o].same && ov[o].poly < i) return ov[o].poly;
            u->along[ov[o].poly] = piece;
        }
    }
    for (Py_ssize_t a = -1; a < nn; a++) { /* the hint first: the ring that covered the last piece */
        if (a == -1 && (hint < 0 || hint == i)) continue;
        Py_ssize_t j = a == -1 ? hint : u->near[a];
        if (a >= 0 && j == hint) continue;
        if (u->along[j] == piece) continue;
        int in = ring_inside(u, j, x, y);
        if (in < 0) return -2;
        if (in) return j;
    }
    return -1;
}

/* Is cell (ix, iy) one that edge e was put in? A long edge (its box spans more than 4
 * cells) is put only in the cells whose centre is within h of its line: ``reach`` is
 * (UNION_EPS + h) times its length. Every edge that crosses e, or runs within
 * UNION_EPS of it, shares one of those cells with it. */
static inline int on_line(const Union *u, const UEdge *e, int ix, int iy, double reach) {
    double mx = u->cx0 + (ix + 0.5) * u->h, my = u->cy0 + (iy + 0.5) * u->h;
    return fabs((e->bx - e->ax) * (my - e->ay) - (e->by - e->ay) * (mx - e->ax)) <= reach;
}

/* The reach of edge k for on_line, or -1.0 if it is short and is in every cell of its box. */
static inline double reach_of(const Union *u, const UEdge *e, const Cells *r) {
    if ((r->ix1 - r->ix0 + 1) * (r->iy1 - r->iy0 + 1) <= 4) return -1.0;
    double dx = e->bx - e->ax, dy = e->by - e->ay;
    return (UNION_EPS + u->h) * sqrt(dx * dx + dy * dy);
}

/* Does cell c hold an edge that keeps a path (or an edge) of ring i with box b from
 * being taken whole: carried 0, any other ring's edge; carried 1, an edge of ring by
 * whose box meets b? */
static inline int cell_blocks(const Union *u, const Box *ebox, Py_ssize_t c, int i, int carried, Py_ssize_t by, const Box *b) {
    if (carried == 0) return u->cell_owner[c] != i && u->cell_owner[c] != -2;
    for (Py_ssize_t q = u->cell_start[c]; q < u->cell_start[c + 1]; q++) {
        if (u->cell_poly[q] != by) continue;
        const Box *fb = &ebox[u->cell_edges[q]];
        if (!(fb->x0 > b->x1 || fb->x1 < b->x0 || fb->y0 > b->y1 || fb->y1 < b->y0)) return 1;
    }
    return 0;
}

/* Can edges k0..k1-1 of ring i (a path) be taken whole, without looking at each?
 * carried 0 (the path starts uncovered): if no other ring has an edge in the cells
 * around it; carried 1 (it starts inside ring by): if none of by's edges comes near.
 * A path of short edges is looked at through the cells of its box; one with a long
 * edge, edge by edge through the cells each is in (on_line): a long edge's box may
 * hold most of the rings. */
static int path_clear(const Union *u, const Box *ebox, const Cells *ecell, Py_ssize_t k0, Py_ssize_t k1, int i, int carried, Py_ssize_t by) {
    Box b = ebox[k0];
    Cells r = ecell[k0];
    int long_edge = 0;
    for (Py_ssize_t k = k0; k < k1; k++) {
        b.x0 = MIN2(b.x0, ebox[k].x0), b.y0 = MIN2(b.y0, ebox[k].y0), b.x1 = MAX2(b.x1, ebox[k].x1), b.y1 = MAX2(b.y1, ebox[k].y1);
        r.ix0 = MIN2(r.ix0, ecell[k].ix0), r.iy0 = MIN2(r.iy0, ecell[k].iy0), r.ix1 = MAX2(r.ix1, ecell[k].ix1), r.iy1 = MAX2(r.iy1, ecell[k].iy1);
        long_edge |= reach_of(u, &u->ue[k], &ecell[k]) >= 0.0;
    }
    if (!long_edge) {
        b.x0 -= UNION_EPS, b.y0 -= UNION_EPS, b.x1 += UNION_EPS, b.y1 += UNION_EPS;
        for (int iy = r.iy0; iy <= r.iy1; iy++)
            for (int ix = r.ix0; ix <= r.ix1; ix++)
                if (cell_blocks(u, ebox, (Py_ssize_t)iy * u->nx + ix, i, carried, by, &b)) return 0;
        return 1;
    }
    for (Py_ssize_t k = k0; k < k1; k++) {
        const UEdge *e = &u->ue[k];
        const Cells *rk = &ecell[k];
        double reach = reach_of(u, e, rk);
        Box bk = ebox[k];
        bk.x0 -= UNION_EPS, bk.y0 -= UNION_EPS, bk.x1 += UNION_EPS, bk.y1 += UNION_EPS;
        for (int iy = rk->iy0; iy <= rk->iy1; iy++)
            for (int ix = rk->ix0; ix <= rk->ix1; ix++)
                if ((reach < 0.0 || on_line(u, e, ix, iy, reach)) && cell_blocks(u, ebox, (Py_ssize_t)iy * u->nx + ix, i, carried, by, &bk)) return 0;
    }
    return 1;
}

/* Do the segments cross at a point inside both (not at an end, not collinear)? */
static int proper_cross(const UEdge *e, const UEdge *f) {
    double dx = e->bx - e->ax, dy = e->by - e->ay, fx = f->bx - f->ax, fy = f->by - f->ay;
    double c1 = dx * (f->ay - e->ay) - dy * (f->ax - e->ax), c2 = dx * (f->by - e->ay) - dy * (f->bx - e->ax);
    double c3 = fx * (e->ay - f->ay) - fy * (e->ax - f->ax), c4 = fx * (e->by - f->ay) - fy * (e->bx - f->ax);
    if (!(c1 * c2 < 0.0 && c3 * c4 < 0.0)) return 0;
    double te = UNION_EPS * sqrt(dx * dx + dy * dy), tf = UNION_EPS * sqrt(fx * fx + fy * fy);
    return ((c1 > te && c2 < -te) || (c1 < -te && c2 > te)) && ((c3 > tf && c4 < -tf) || (c3 < -tf && c4 > tf));
}

/* The area, -1.0 if a ring crosses itself or is not finite, -2.0 out of memory.
 * centres: one point per ring (each robot's reported position) or NULL; a ring
 * star-shaped about its centre is known not to cross itself, so its own edges are
 * not tested against each other (the vertices' mean is tried without centres). */
static double union_area_of(const double *v, const long long *off, Py_ssize_t M, const double *centres) {
    double result = -2.0;
    Py_ssize_t V = off[M];
    Union u = {0};
    pool_reset();
    UEdge *ue = pool_alloc((size_t)MAX2(V, 1) * sizeof(UEdge), 0);
    Box *ebox = pool_alloc((size_t)MAX2(V, 1) * sizeof(Box), 0);
    Cells *ecell = pool_alloc((size_t)MAX2(V, 1) * sizeof(Cells), 0);
    Box *pbox = pool_alloc((size_t)MAX2(M, 1) * sizeof(Box), 0);
    u.up = pool_alloc((size_t)MAX2(M, 1) * sizeof(UPoly), 1);
    double *ts = NULL;
    Overlap *ov = NULL;
    Py_ssize_t ts_cap = 0, ov_cap = 0, cand_cap = 0;
    u.ue = ue;
    u.pbox = pbox;
    if (!ue || !ebox || !ecell || !pbox || !u.up) goto done;
    for (Py_ssize_t k = 0; k < V; k++) {
        if (!isfinite(v[2 * k]) || !isfinite(v[2 * k + 1])) {
            result = -1.0;
            goto done;
        }
    }
    if (V == 0) {
        result = 0.0;
        goto done;
    }
    double gx0 = v[0], gx1 = v[0], gy0 = v[1], gy1 = v[1];
    for (Py_ssize_t k = 1; k < V; k++) {
        gx0 = MIN2(gx0, v[2 * k]), gx1 = MAX2(gx1, v[2 * k]);
        gy0 = MIN2(gy0, v[2 * k + 1]), gy1 = MAX2(gy1, v[2 * k + 1]);
    }
    double ox = 0.5 * (gx0 + gx1), oy = 0.5 * (gy0 + gy1);

    /* The rings' edges, each ring counter-clockwise, without zero-length edges. */
    Py_ssize_t E = 0;
    for (Py_ssize_t i = 0; i < M; i++) {
        Py_ssize_t a = off[i], n = off[i + 1] - off[i];
        UPoly *p = &u.up[i];
        p->e0 = p->e1 = E;
        if (n < 3) continue;
        double area2 = 0.0, mx = 0.0, my = 0.0;
        for (Py_ssize_t k = 0; k < n; k++) {
            Py_ssize_t k1 = k + 1 < n ? k + 1 : 0;
            area2 += (v[2 * (a + k)] - ox) * (v[2 * (a + k1) + 1] - oy) - (v[2 * (a + k1)] - ox) * (v[2 * (a + k) + 1] - oy);
            mx += v[2 * (a + k)] - ox;
            my += v[2 * (a + k) + 1] - oy;
        }
        if (!(area2 != 0.0)) { /* all on a line, or lobes that cancel (it crosses itself) */
            result = -1.0;
            goto done;
        }
        int flip = area2 < 0.0; /* clockwise: walk it backwards */
        for (Py_ssize_t k = 0; k < n; k++) {
            Py_ssize_t k1 = k + 1 < n ? k + 1 : 0;
            Py_ssize_t s = flip ? n - 1 - k : k, t = flip ? n - 1 - k1 : k1;
            double ax = v[2 * (a + s)] - ox, ay = v[2 * (a + s) + 1] - oy, bx = v[2 * (a + t)] - ox, by = v[2 * (a + t) + 1] - oy;
            if (ax == bx && ay == by) continue;
            ue[E] = (UEdge){ax, ay, bx, by, (int)i};
            ebox[E] = (Box){MIN2(ax, bx), MIN2(ay, by), MAX2(ax, bx), MAX2(ay, by)};
            E++;
        }
        p->e1 = E;
        if (p->e1 - p->e0 < 3) {
            E = p->e1 = p->e0;
            continue;
        }
        Box *b = &pbox[i];
        *b = ebox[p->e0];
        /* A ring that doubles back on itself (a spike of no width) is not simple;
         * with every turn counter-clockwise about the centre and one turn in all,
         * it is star-shaped about it. */
        double cx = centres ? centres[2 * i] - ox : mx / (double)n, cy = centres ? centres[2 * i + 1] - oy : my / (double)n;
        int star = isfinite(cx) && isfinite(cy), turns = 0;
        for (Py_ssize_t k = p->e0; k < p->e1; k++) {
            const UEdge *e = &ue[k], *f = &ue[k + 1 < p->e1 ? k + 1 : p->e0];
            b->x0 = MIN2(b->x0, ebox[k].x0), b->y0 = MIN2(b->y0, ebox[k].y0);
            b->x1 = MAX2(b->x1, ebox[k].x1), b->y1 = MAX2(b->y1, ebox[k].y1);
            double dx = e->bx - e->ax, dy = e->by - e->ay, fx = f->bx - f->ax, fy = f->by - f->ay;
            double cr = dx * fy - dy * fx;
            if (dx * fx + dy * fy < 0.0 && fabs(cr) <= UNION_EPS * sqrt((dx * dx + dy * dy) * (fx * fx + fy * fy))) {
                result = -1.0;
                goto done;
            }
            if (star) {
                double px = e->ax - cx, py = e->ay - cy, qx = e->bx - cx, qy = e->by - cy;
                double turn = px * qy - py * qx;
                if (turn < 0.0 && turn < -STAR_TOL * sqrt((px * px + py * py) * (qx * qx + qy * qy)))
                    star = 0;
                else if ((py > 0.0) != (qy > 0.0) && py * (qx - px) - px * (qy - py) < 0.0 && (qy > 0.0))
                    turns++;
            }
        }
        p->star = star && turns == 1;
    }
    if (E == 0) {
        result = 0.0;
        goto done;
    }

    /* A uniform grid of every edge, about one cell per edge; an edge is in every cell
     * its box (padded by UNION_EPS) meets, a long one only in those its line passes. */
    double W = gx1 - gx0, H = gy1 - gy0;
    double h = 1.6 * sqrt(MAX2(W * H, 1e-30) / (double)E); /* 1.6: measured best at 64 robots */
    h = MAX2(h, MAX2(W, H) / 1024.0);
    if (!(h > 0.0)) h = 1.0;
    u.h = h;
    u.nx = (int)(W / h) + 1, u.ny = (int)(H / h) + 1;
    u.cx0 = gx0 - ox, u.cy0 = gy0 - oy;
    Py_ssize_t ncell = (Py_ssize_t)u.nx * u.ny;
    double inv_h = 1.0 / h;
    u.cell_start = pool_alloc(((size_t)ncell + 1) * sizeof(Py_ssize_t), 1);
    u.cell_owner = pool_alloc((size_t)ncell * sizeof(int), 0);
    if (!u.cell_start || !u.cell_owner) goto done;
    for (Py_ssize_t c = 0; c < ncell; c++) u.cell_owner[c] = -2;
#define CELL_RANGE(bx0, by0, bx1, by1)                                                     \
    int ix0 = (int)(((bx0) - UNION_EPS - u.cx0) * inv_h), ix1 = (int)(((bx1) + UNION_EPS - u.cx0) * inv_h); \
    int iy0 = (int)(((by0) - UNION_EPS - u.cy0) * inv_h), iy1 = (int)(((by1) + UNION_EPS - u.cy0) * inv_h); \
    ix0 = ix0 < 0 ? 0 : (ix0 >= u.nx ? u.nx - 1 : ix0);                                    \
    ix1 = ix1 < 0 ? 0 : (ix1 >= u.nx ? u.nx - 1 : ix1);                                    \
    iy0 = iy0 < 0 ? 0 : (iy0 >= u.ny ? u.ny - 1 : iy0);                                    \
    iy1 = iy1 < 0 ? 0 : (iy1 >= u.ny ? u.ny - 1 : iy1);
    for (int pass = 0; pass < 2; pass++) {
        Py_ssize_t *fill = NULL;
        if (pass == 1) {
            for (Py_ssize_t c = 0; c < ncell; c++) u.cell_start[c + 1] += u.cell_start[c];
            u.cell_edges = pool_alloc((size_t)MAX2(u.cell_start[ncell], 1) * sizeof(Py_ssize_t), 0);
            u.cell_poly = pool_alloc((size_t)MAX2(u.cell_start[ncell], 1) * sizeof(int), 0);
            fill = pool_alloc((size_t)ncell * sizeof(Py_ssize_t), 1);
            if (!u.cell_edges || !u.cell_poly || !fill) goto done;
        }
        for (Py_ssize_t k = 0; k < E; k++) {
            const UEdge *e = &ue[k];
            const Box *b = &ebox[k];
            if (pass == 0) {
                CELL_RANGE(b->x0, b->y0, b->x1, b->y1)
                ecell[k] = (Cells){ix0, ix1, iy0, iy1};
            }
            int ix0 = ecell[k].ix0, ix1 = ecell[k].ix1, iy0 = ecell[k].iy0, iy1 = ecell[k].iy1;
            double reach = reach_of(&u, e, &ecell[k]);
            for (int iy = iy0; iy <= iy1; iy++) {
                for (int ix = ix0; ix <= ix1; ix++) {
                    if (reach >= 0.0 && !on_line(&u, e, ix, iy, reach)) continue;
                    Py_ssize_t c = (Py_ssize_t)iy * u.nx + ix;
                    if (pass == 0) {
                        u.cell_start[c + 1]++;
                        u.cell_owner[c] = u.cell_owner[c] == -2 || u.cell_owner[c] == e->poly ? e->poly : -1;
                    } else {
                        u.cell_poly[u.cell_start[c] + fill[c]] = e->poly;
                        u.cell_edges[u.cell_start[c] + fill[c]++] = k;
                    }
                }
            }
        }
    }

    /* For each ring, the other rings whose boxes meet its box. */
    u.cand_start = pool_alloc(((size_t)M + 1) * sizeof(Py_ssize_t), 1);
    u.near = pool_alloc((size_t)MAX2(M, 1) * sizeof(Py_ssize_t), 0);
    u.along = pool_alloc((size_t)MAX2(M, 1) * sizeof(Py_ssize_t), 1);
    u.met = pool_alloc((size_t)E * sizeof(Py_ssize_t), 1);
    if (!u.cand_start || !u.near || !u.along || !u.met) goto done;
    for (Py_ssize_t i = 0; i < M; i++) {
        u.cand_start[i + 1] = u.cand_start[i];
        if (u.up[i].e1 == u.up[i].e0) continue;
        const Box *bi = &pbox[i];
        for (Py_ssize_t j = 0; j < M; j++) {
            const Box *bj = &pbox[j];
            if (j == i || u.up[j].e1 == u.up[j].e0) continue;
            if (bj->x0 > bi->x1 + UNION_EPS || bj->x1 < bi->x0 - UNION_EPS || bj->y0 > bi->y1 + UNION_EPS || bj->y1 < bi->y0 - UNION_EPS) continue;
            if (grow((void **)&u.cand, &cand_cap, u.cand_start[i + 1] + 1, sizeof(Py_ssize_t)) < 0) goto done;
            u.cand[u.cand_start[i + 1]++] = j;
        }
    }

    double area2 = 0.0;
    /* Walking a ring: the end of the last edge is covered by ring `by` (carried 1),
     * or by none (carried 0), or not known (-1: a boundary passed near it). */
    int carried = -1;
    Py_ssize_t by = -1, next_try = 0;
    for (Py_ssize_t k = 0; k < E; k++) {
        const UEdge *e = &ue[k];
        int i = e->poly;
        const UPoly *pi = &u.up[i];
        if (k == pi->e0) carried = -1, by = -1;
        if (pi->star && carried >= 0 && k >= next_try) {
            /* Most of a ring is far from other boundaries: take PATH edges at once. */
            Py_ssize_t k1 = MIN2(k + PATH, pi->e1);
            if (k1 - k > 1 && path_clear(&u, ebox, ecell, k, k1, i, carried, by)) {
                for (; carried == 0 && k < k1; k++) area2 += ue[k].ax * ue[k].by - ue[k].bx * ue[k].ay;
                k = k1 - 1;
                continue;
            }
            next_try = k + PATH;
        }
        double dx = e->bx - e->ax, dy = e->by - e->ay, cross = e->ax * e->by - e->bx * e->ay;
        double ex0 = ebox[k].x0 - UNION_EPS, ey0 = ebox[k].y0 - UNION_EPS, ex1 = ebox[k].x1 + UNION_EPS, ey1 = ebox[k].y1 + UNION_EPS;
        int ix0 = ecell[k].ix0, ix1 = ecell[k].ix1, iy0 = ecell[k].iy0, iy1 = ecell[k].iy1;
        double reach = reach_of(&u, e, &ecell[k]); /* only the cells the edge is in are looked at */
#define OFF_LINE(ix, iy) (reach >= 0.0 && !on_line(&u, e, ix, iy, reach))
        int quiet = pi->star;
        for (int iy = iy0; iy <= iy1 && quiet; iy++) {
            for (int ix = ix0; ix <= ix1 && quiet; ix++) {
                if (OFF_LINE(ix, iy)) continue;
                int owner = u.cell_owner[(Py_ssize_t)iy * u.nx + ix];
                quiet = owner == i || owner == -2;
            }
        }
        /* Quiet: no other ring's boundary comes near this edge, so it is covered or not
         * all along, as the last edge ended (or as its midpoint is). */
        if (quiet && carried >= 0) {
            if (!carried) area2 += cross;
            continue;
        }
        if (carried == 1 && pi->star) {
            /* Inside ring `by` at its start: all of it is, if none of by's edges is near. */
            const Box pad = {ex0, ey0, ex1, ey1};
            int clear = 1;
            for (int iy = iy0; iy <= iy1 && clear; iy++)
                for (int ix = ix0; ix <= ix1 && clear; ix++)
                    clear = OFF_LINE(ix, iy) || !cell_blocks(&u, ebox, (Py_ssize_t)iy * u.nx + ix, i, 1, by, &pad);
            if (clear) continue;
        }
        Py_ssize_t nn = 0;
        for (Py_ssize_t c = u.cand_start[i]; c < u.cand_start[i + 1]; c++) {
            const Box *bj = &pbox[u.cand[c]];
            if (bj->x0 > ex1 || bj->x1 < ex0 || bj->y0 > ey1 || bj->y1 < ey0) continue;
            u.near[nn++] = u.cand[c];
        }
        if (nn == 0 && pi->star) { /* no other ring reaches this edge */
            area2 += cross;
            carried = 0;
            continue;
        }
        if (quiet) {
            by = nn ? covered_at(&u, nn, i, e->ax + 0.5 * dx, e->ay + 0.5 * dy, 0.5, NULL, 0, -1) : -1;
            if (by == -2) goto done;
            if (by < 0) area2 += cross;
            carried = by >= 0;
            continue;
        }
        double len2 = dx * dx + dy * dy, len = sqrt(len2);
        int near_start = 0, near_end = 0;
        Py_ssize_t nts = 0, nov = 0;
        if (grow((void **)&ts, &ts_cap, 2, sizeof(double)) < 0) goto done;
        ts[nts++] = 0.0;
        ts[nts++] = 1.0;
        Py_ssize_t prev = k == pi->e0 ? pi->e1 - 1 : k - 1, next = k + 1 == pi->e1 ? pi->e0 : k + 1;
        for (int iy = iy0; iy <= iy1; iy++) {
            for (int ix = ix0; ix <= ix1; ix++) {
                if (OFF_LINE(ix, iy)) continue;
                Py_ssize_t c = (Py_ssize_t)iy * u.nx + ix;
                for (Py_ssize_t q = u.cell_start[c]; q < u.cell_start[c + 1]; q++) {
                    Py_ssize_t fk = u.cell_edges[q];
                    if (u.met[fk] == k + 1) continue; /* met in another cell already */
                    u.met[fk] = k + 1;
                    const Box *fb = &ebox[fk];
                    if (fb->x0 > ex1 || fb->x1 < ex0 || fb->y0 > ey1 || fb->y1 < ey0) continue;
                    const UEdge *f = &ue[fk];
                    if (f->poly == i) {
                        if (!pi->star && fk != k && fk != prev && fk != next && proper_cross(e, f)) {
                            result = -1.0;
                            goto done;
                        }
                        continue;
                    }
                    double c1 = (dx * (f->ay - e->ay) - dy * (f->ax - e->ax)) / len;
                    double c2 = (dx * (f->by - e->ay) - dy * (f->bx - e->ax)) / len;
                    if (fabs(c1) <= UNION_EPS && fabs(c2) <= UNION_EPS) {
                        double tc = (dx * (f->ax - e->ax) + dy * (f->ay - e->ay)) / len2;
                        double td = (dx * (f->bx - e->ax) + dy * (f->by - e->ay)) / len2;
                        double lo = MAX2(0.0, MIN2(tc, td)), hi = MIN2(1.0, MAX2(tc, td));
                        if (!(hi > lo)) continue;
                        if (grow((void **)&ov, &ov_cap, nov + 1, sizeof(Overlap)) < 0 || grow((void **)&ts, &ts_cap, nts + 2, sizeof(double)) < 0) goto done;
                        ov[nov++] = (Overlap){lo, hi, f->poly, td > tc};
                        ts[nts++] = lo;
                        ts[nts++] = hi;
                        near_start = near_end = 1;
                        continue;
                    }
                    if ((c1 > UNION_EPS && c2 > UNION_EPS) || (c1 < -UNION_EPS && c2 < -UNION_EPS)) continue;
                    /* f meets the band around A-B: where its line crosses A-B's. */
                    double s = c1 == c2 ? 0.0 : clip(c1 / (c1 - c2), 0.0, 1.0);
                    double px = f->ax + s * (f->bx - f->ax), py = f->ay + s * (f->by - f->ay);
                    double t = (dx * (px - e->ax) + dy * (py - e->ay)) / len2;
                    if (t * len <= 2.0 * UNION_EPS) near_start = 1;
                    if ((1.0 - t) * len <= 2.0 * UNION_EPS) near_end = 1;
                    if (t > 0.0 && t < 1.0) {
                        if (grow((void **)&ts, &ts_cap, nts + 1, sizeof(double)) < 0) goto done;
                        ts[nts++] = t;
                    }
                }
            }
        }
        if (nn == 0) {
            area2 += cross;
            carried = near_end ? -1 : 0;
            continue;
        }
        if (nts == 2 && !near_start && carried >= 0) {
            if (!carried) area2 += cross;
            if (near_end) carried = -1;
            continue;
        }
        if (nts > 32) { /* many robots see the same wall: many breakpoints */
            qsort(ts, (size_t)nts, sizeof(double), cmp_double);
        } else {
            for (Py_ssize_t q = 1; q < nts; q++) { /* a few breakpoints: insertion sort */
                double t = ts[q];
                Py_ssize_t r = q;
                for (; r > 0 && ts[r - 1] > t; r--) ts[r] = ts[r - 1];
                ts[r] = t;
            }
        }
        double uncovered = 0.0;
        Py_ssize_t hint = by;
        for (Py_ssize_t q = 0; q + 1 < nts; q++) {
            double t0 = ts[q], t1 = ts[q + 1];
            if (!(t1 > t0)) continue;
            double tm = 0.5 * (t0 + t1);
            by = covered_at(&u, nn, i, e->ax + tm * dx, e->ay + tm * dy, tm, ov, nov, hint);
            if (by >= 0) hint = by;
            if (by == -2) goto done;
            if (by < 0) uncovered += t1 - t0;
            carried = by >= 0;
        }
        if (near_end) carried = -1;
        area2 += uncovered * cross;
    }
#undef CELL_RANGE
#undef OFF_LINE
    result = 0.5 * area2;
done:
    free(u.cand);
    free(ts);
    free(ov);
    return result;
}

/* union_area(rings, offsets[, centres]) -> float */
static PyObject *union_area(PyObject *self, PyObject *args) {
    Py_buffer rb, ob, cb = {0};
    if (!PyArg_ParseTuple(args, "y*y*|y*", &rb, &ob, &cb)) return NULL;
    Py_ssize_t M = ob.len / (Py_ssize_t)sizeof(long long) - 1;
    const long long *off = (const long long *)ob.buf;
    PyObject *result = NULL;
    if (M < 0 || off[0] != 0 || off[M] * (Py_ssize_t)(2 * sizeof(double)) != rb.len) {
        PyErr_SetString(PyExc_ValueError, "union_area: offsets do not describe the rings given");
        goto done;
    }
    if (cb.buf && cb.len != M * (Py_ssize_t)(2 * sizeof(double))) {
        PyErr_SetString(PyExc_ValueError, "union_area: centres are not (M, 2) for the M rings given");
        goto done;
    }
    for (Py_ssize_t i = 0; i < M; i++) {
        if (off[i + 1] < off[i]) {
            PyErr_SetString(PyExc_ValueError, "union_area: offsets decrease");
            goto done;
        }
    }
    double a;
    const double *centres = cb.buf ? (const double *)cb.buf : NULL;
    a = union_area_of((const double *)rb.buf, off, M, centres); /* with the GIL: it guards the pool */
    if (a == -2.0)
        PyErr_NoMemory();
    else
        result = PyFloat_FromDouble(a);
done:
    PyBuffer_Release(&rb);
    PyBuffer_Release(&ob);
    if (cb.buf) PyBuffer_Release(&cb);
    return result;
}

static PyMethodDef methods[] = {
    {"visibility", visibility, METH_VARARGS, "visibility(edges, px, py, r, arc_step) -> bytes of (n, 2) float64"},
    {"safe_points", safe_points, METH_VARARGS, "safe_points(ring, points, radius) -> bytes of (N,) uint8"},
    {"feasible", feasible, METH_VARARGS, "feasible(rings, offsets, candidates, radius, separation) -> bytes of (N,) uint8"},
    {"union_area", union_area, METH_VARARGS, "union_area(rings, offsets[, centres]) -> float, or -1.0 if a ring is not simple"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernels", "Compiled geometry kernels.", -1, methods};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
