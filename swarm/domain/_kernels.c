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

/* One ring prepared for safe-point queries: dist(q, edge) >= dist(c, edge) - |q - c|
 * for any point c, so with c the vertices' mean most edges (the range arcs, far from
 * the candidates) are ruled out by one comparison instead of a point-segment distance. */
typedef struct {
    const double *v;
    Py_ssize_t nv;
    double cx, cy;
    double *reach;
} Ring;

static int ring_prepare(Ring *g, const double *v, Py_ssize_t nv) {
    g->v = v;
    g->nv = nv;
    g->cx = g->cy = 0.0;
    g->reach = NULL;
    if (nv < 3) return 0;
    g->reach = malloc(nv * sizeof(double));
    if (!g->reach) return -1;
    for (Py_ssize_t k = 0; k < nv; k++) {
        g->cx += v[2 * k];
        g->cy += v[2 * k + 1];
    }
    g->cx /= (double)nv;
    g->cy /= (double)nv;
    for (Py_ssize_t k = 0; k < nv; k++) {
        Py_ssize_t k1 = k + 1 < nv ? k + 1 : 0;
        g->reach[k] = sqrt(seg_dist2(g->cx, g->cy, v[2 * k], v[2 * k + 1], v[2 * k1], v[2 * k1 + 1]));
    }
    return 0;
}

/* Inside the ring (even-odd) and farther than radius from each of its edges. */
static int ring_safe(const Ring *g, double x, double y, double radius) {
    if (g->nv < 3) return 0;
    const double *v = g->v;
    /* Slightly generous (1e-9 m) so that rounding in the bound never skips an edge
     * that is in fact within the radius. */
    double lim = hypot(x - g->cx, y - g->cy) + radius + 1e-9;
    double r2 = radius * radius;
    int in = 0;
    for (Py_ssize_t k = 0; k < g->nv; k++) {
        Py_ssize_t k1 = k + 1 < g->nv ? k + 1 : 0;
        double x0 = v[2 * k], y0 = v[2 * k + 1], x1 = v[2 * k1], y1 = v[2 * k1 + 1];
        if ((y0 > y) != (y1 > y) && x < x0 + (y - y0) * (x1 - x0) / (y1 - y0)) in = !in;
        if (g->reach[k] <= lim && seg_dist2(x, y, x0, y0, x1, y1) <= r2) return 0;
    }
    return in;
}

static PyObject *safe_points(PyObject *self, PyObject *args) {
    Py_buffer ring, pts;
    double radius;
    if (!PyArg_ParseTuple(args, "y*y*d", &ring, &pts, &radius)) return NULL;
    const double *p = (const double *)pts.buf;
    Py_ssize_t np_ = pts.len / (Py_ssize_t)(2 * sizeof(double));
    Ring g;
    PyObject *result = NULL;
    if (ring_prepare(&g, (const double *)ring.buf, ring.len / (Py_ssize_t)(2 * sizeof(double))) < 0) {
        PyErr_NoMemory();
    } else if ((result = PyBytes_FromStringAndSize(NULL, np_)) != NULL) {
        unsigned char *ok = (unsigned char *)PyBytes_AS_STRING(result);
        for (Py_ssize_t i = 0; i < np_; i++) ok[i] = (unsigned char)ring_safe(&g, p[2 * i], p[2 * i + 1], radius);
    }
    free(g.reach);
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
    for (Py_ssize_t i = 0; i < M; i++) {
        if (ring_prepare(&g[i], rings + 2 * off[i], off[i + 1] - off[i]) < 0) {
            PyErr_NoMemory();
            goto done;
        }
    }
    result = PyBytes_FromStringAndSize(NULL, N);
    if (!result) goto done;
    unsigned char *ok = (unsigned char *)PyBytes_AS_STRING(result);
    double sep2 = separation * separation;
    for (Py_ssize_t n = 0; n < N; n++) {
        const double *x = c + 2 * M * n;
        int good = 1;
        for (Py_ssize_t i = 0; i < M && good; i++) good = ring_safe(&g[i], x[2 * i], x[2 * i + 1], radius);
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
        for (Py_ssize_t i = 0; i < M; i++) free(g[i].reach);
        free(g);
    }
    PyBuffer_Release(&rb);
    PyBuffer_Release(&ob);
    PyBuffer_Release(&cb);
    return result;
}

static PyMethodDef methods[] = {
    {"visibility", visibility, METH_VARARGS, "visibility(edges, px, py, r, arc_step) -> bytes of (n, 2) float64"},
    {"safe_points", safe_points, METH_VARARGS, "safe_points(ring, points, radius) -> bytes of (N,) uint8"},
    {"feasible", feasible, METH_VARARGS, "feasible(rings, offsets, candidates, radius, separation) -> bytes of (N,) uint8"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernels", "Compiled geometry kernels.", -1, methods};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
