/* The scatter of DoF-NeRF (Algorithm 1) as a compiled CPU kernel: forward and analytic backward.
 *
 * Built and loaded by dofnerf/ops/scatter_native.py (plain C, no Python or torch headers; called
 * through ctypes on contiguous tensors). Same sums as the torch fast path of scatter.py:
 *
 *   acc[p] = sum over sources q with p - q = o in q's window of  w(r_q, class(o)) * [lin_q, 1]
 *   w(r, c) = sigmoid(8 (r k_c - l_c)) / (r^2 + RADIUS_SQ_OFFSET)
 *
 * q's window: max(|o_y|, |o_x|) <= floor(r_q) + 1, clipped to the reach (ry, rx) of the call. Offsets
 * with equal (k, l) form one class (the caller's plan); the classes come sorted by their ring
 * max(|o_y|, |o_x|), so a source of window h needs the weights of the first classes only. Work is the
 * sum of the sources' own windows (a small radius costs a 3x3 window, however large the call's reach).
 *
 * Determinism: every output element is summed in an order fixed by the shapes alone, whatever the
 * thread count. Forward: images up to BAND_ROWS rows are scattered source by source (row-major) straight
 * into the output, whole images per thread; taller images, one at a time, in bands of BAND_ROWS source
 * rows, each band into its own buffer, the buffers then added into the output in band order. Backward:
 * a gather per source (each gradient element written by one thread, its window in a fixed order).
 * Threads: POSIX threads started per call (the caller asks for one thread on small inputs).
 *
 * Entry points: dof_scatter_forward / dof_scatter_backward (the sums alone) and dof_defocus_forward /
 * dof_defocus_backward (the whole op: the gamma power before the sums, the normalisation and the root
 * after them, with the floors of scatter.py passed in).
 *
 * Numerical notes: the sigmoid is 1 / (1 + exp(-z)); for z far below 0, exp(-z) overflows to inf and the
 * weight is exactly 0 (the torch path gives a subnormal instead: a difference under 1e-38). 1 - s is
 * computed as 1 / (1 + exp(z)), not as 1 - s (no cancellation for z >> 0). RADIUS_SQ_OFFSET is passed
 * in by the caller (the constant of scatter.py).
 */
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <stddef.h>
#include <string.h>

/* source rows per band of the forward on images taller than this (fixed: the summation order, hence
 * the result bits, depend on the shapes only, never on the thread count) */
#define BAND_ROWS 32
#define MAX_THREADS 64
/* most channels a call takes (the backward sums a source's channel gradients in a local array); the
 * entry points return 2 for more */
#define MAX_CHANNELS 64

/* Largest exponent, 8 l, for which exp(8 l) is split off the sigmoid (see plan_t.exp_8l): keeps exp(8 l)
 * and exp(-8 r) finite and non-zero in double (exp overflows at 709.8), so the product has no 0 * inf */
#define SPLIT_EXP_MAX 700.0

typedef struct {
    int B, H, W, C, ry, rx, n_classes;
    const double *class_k, *class_l;
    const int *class_ring, *offset_class;
    double radius_sq_offset;
    /* round aperture (every k = 1) with 8 l <= SPLIT_EXP_MAX for every class: the sigmoid's
     * exp(-8 (r - l)) is computed as exp(-8 r) * exp(8 l), one exp per source instead of one per class;
     * exp_8l[c] = exp(8 l_c) (double). NULL: one exp per class */
    double *exp_8l;
} plan_t;

/* fills p; 0 on success, 1 out of memory, 2 a channel count outside 1..MAX_CHANNELS (every entry point
 * starts here, so the bound is checked once for all of them) */
static int plan_init(plan_t *p, int B, int H, int W, int C, int ry, int rx, const double *class_k,
                     const double *class_l, const int *class_ring, int n_classes, const int *offset_class,
                     double radius_sq_offset) {
    if (C < 1 || C > MAX_CHANNELS) return 2;
    plan_t q = {B, H, W, C, ry, rx, n_classes, class_k, class_l, class_ring, offset_class, radius_sq_offset,
                NULL};
    int split = 1;
    for (int c = 0; c < n_classes; c++)
        if (class_k[c] != 1.0 || 8.0 * class_l[c] > SPLIT_EXP_MAX) split = 0;
    if (split) {
        q.exp_8l = (double *)malloc(sizeof(double) * (size_t)(n_classes > 0 ? n_classes : 1));
        if (!q.exp_8l) return 1;
        for (int c = 0; c < n_classes; c++) q.exp_8l[c] = exp(8.0 * class_l[c]);
    }
    *p = q;
    return 0;
}

/* window half-width of a source of radius r, clipped to the largest ring of the plan */
static int window_of(double r, int max_ring) {
    if (!(r < (double)max_ring)) return max_ring;
    int h = (int)floor(r) + 1;
    return h < max_ring ? h : max_ring;
}

#define DEFINE_KERNELS(T, SUFFIX, EXP, POW, SQRT, FABS)                                                                  \
                                                                                                        \
/* weights (and d/dr) of the classes a source of radius r reaches: wc[c], dwc[c] for c < returned n */  \
static int class_weights_##SUFFIX(const plan_t *p, T r, int h, T *wc, T *dwc) {                         \
    const T inv = (T)1 / (r * r + (T)p->radius_sq_offset);                                              \
    int n = 0;                                                                                          \
    while (n < p->n_classes && p->class_ring[n] <= h) n++;                                              \
    /* e = exp(-z), z = 8 (r k - l); s = 1 / (1 + e); 1 - s = e s (no cancellation for z >> 0);         \
       e = inf (z < -88 in float): s = 0 and 1 - s = 1 */                                               \
    if (p->exp_8l && (double)r * 8.0 <= SPLIT_EXP_MAX) {                                                \
        const double e_r = exp(-8.0 * (double)r);                                                       \
        for (int c = 0; c < n; c++) {                                                                   \
            const T e = (T)(e_r * p->exp_8l[c]);                                                        \
            const T s = (T)1 / ((T)1 + e);                                                              \
            wc[c] = s * inv;                                                                            \
            if (dwc) {                                                                                  \
                const T one_minus_s = isinf(e) ? (T)1 : e * s;                                          \
                dwc[c] = ((T)8 * one_minus_s - (T)2 * r * inv) * wc[c];                                 \
            }                                                                                           \
        }                                                                                               \
        return n;                                                                                       \
    }                                                                                                   \
    for (int c = 0; c < n; c++) {                                                                       \
        const T k = (T)p->class_k[c], l = (T)p->class_l[c];                                             \
        const T e = EXP((T)8 * (l - r * k));                                                            \
        const T s = (T)1 / ((T)1 + e);                                                                  \
        wc[c] = s * inv;                                                                                \
        if (dwc) {                                                                                      \
            const T one_minus_s = isinf(e) ? (T)1 : e * s;                                              \
            dwc[c] = ((T)8 * k * one_minus_s - (T)2 * r * inv) * wc[c];                                 \
        }                                                                                               \
    }                                                                                                   \
    return n;                                                                                           \
}                                                                                                       \
                                                                                                        \
/* scatter the sources of rows [y0, y1) of image b into out, whose row 0 is image row out_y0 and which  \
 * holds out_rows rows of W (C + 1) values; wc a scratch of n_classes */                                \
static void forward_rows_##SUFFIX(const plan_t *p, const T *lin, const T *r, int b, int y0, int y1,     \
                                  T *out, int out_y0, int out_rows, T *wc) {                            \
    const int H = p->H, W = p->W, C = p->C, C1 = C + 1;                                                 \
    const int max_ring = p->ry > p->rx ? p->ry : p->rx;                                                 \
    const int ncols = 2 * p->rx + 1;                                                                    \
    for (int y = y0; y < y1; y++) {                                                                     \
        for (int x = 0; x < W; x++) {                                                                   \
            const size_t q = ((size_t)b * H + y) * W + x;                                               \
            const T rq = r[q];                                                                          \
            const int h = window_of((double)rq, max_ring);                                              \
            class_weights_##SUFFIX(p, rq, h, wc, NULL);                                                 \
            const T *src = lin + q * C;                                                                 \
            const int hy = h < p->ry ? h : p->ry, hx = h < p->rx ? h : p->rx;                           \
            /* targets inside the image and the output block */                                         \
            int dy0 = -hy, dy1 = hy, dx0 = -hx, dx1 = hx;                                               \
            if (y + dy0 < out_y0) dy0 = out_y0 - y;                                                     \
            if (y + dy1 > out_y0 + out_rows - 1) dy1 = out_y0 + out_rows - 1 - y;                       \
            if (y + dy0 < 0) dy0 = -y;                                                                  \
            if (y + dy1 > H - 1) dy1 = H - 1 - y;                                                       \
            if (x + dx0 < 0) dx0 = -x;                                                                  \
            if (x + dx1 > W - 1) dx1 = W - 1 - x;                                                       \
            if (C == 3) {                                                                               \
                const T s0 = src[0], s1 = src[1], s2 = src[2];                                          \
                for (int dy = dy0; dy <= dy1; dy++) {                                                   \
                    const int *restrict row_class = p->offset_class + (size_t)(dy + p->ry) * ncols + p->rx;\
                    T *restrict dst = out + ((size_t)(y + dy - out_y0) * W + x) * 4;                    \
                    for (int dx = dx0; dx <= dx1; dx++) {                                               \
                        const T w = wc[row_class[dx]];                                                  \
                        T *restrict d = dst + 4 * dx;                                                   \
                        d[0] += w * s0;                                                                 \
                        d[1] += w * s1;                                                                 \
                        d[2] += w * s2;                                                                 \
                        d[3] += w;                                                                      \
                    }                                                                                   \
                }                                                                                       \
            } else {                                                                                    \
                for (int dy = dy0; dy <= dy1; dy++) {                                                   \
                    const int *restrict row_class = p->offset_class + (size_t)(dy + p->ry) * ncols + p->rx;\
                    T *restrict dst = out + ((size_t)(y + dy - out_y0) * W + x) * C1;                   \
                    for (int dx = dx0; dx <= dx1; dx++) {                                               \
                        const T w = wc[row_class[dx]];                                                  \
                        T *restrict d = dst + (ptrdiff_t)C1 * dx;                                       \
                        for (int c = 0; c < C; c++) d[c] += w * src[c];                                 \
                        d[C] += w;                                                                      \
                    }                                                                                   \
                }                                                                                       \
            }                                                                                           \
        }                                                                                               \
    }                                                                                                   \
}                                                                                                       \
/* gradients of the sources of rows [y0, y1) of image b */                                              \
static void backward_rows_##SUFFIX(const plan_t *p, const T *lin, const T *r, const T *g, int b,        \
                                   int y0, int y1, T *grad_lin, T *grad_r, T *wc, T *dwc) {             \
    const int H = p->H, W = p->W, C = p->C, C1 = C + 1;                                                 \
    const int max_ring = p->ry > p->rx ? p->ry : p->rx;                                                 \
    const int ncols = 2 * p->rx + 1;                                                                    \
    const int want_r = grad_r != NULL;                                                                  \
    for (int y = y0; y < y1; y++) {                                                                     \
        for (int x = 0; x < W; x++) {                                                                   \
            const size_t q = ((size_t)b * H + y) * W + x;                                               \
            const T rq = r[q];                                                                          \
            const int h = window_of((double)rq, max_ring);                                              \
            class_weights_##SUFFIX(p, rq, h, wc, grad_r ? dwc : NULL);                                  \
            const T *src = lin + q * C;                                                                 \
            const int hy = h < p->ry ? h : p->ry, hx = h < p->rx ? h : p->rx;                           \
            int dy0 = -hy, dy1 = hy, dx0 = -hx, dx1 = hx;                                               \
            if (y + dy0 < 0) dy0 = -y;                                                                  \
            if (y + dy1 > H - 1) dy1 = H - 1 - y;                                                       \
            if (x + dx0 < 0) dx0 = -x;                                                                  \
            if (x + dx1 > W - 1) dx1 = W - 1 - x;                                                       \
            T gl[MAX_CHANNELS];                                                                         \
            for (int c = 0; c < C; c++) gl[c] = 0;                                                      \
            T gr = 0;                                                                                   \
            if (C == 3) {                                                                               \
                const T s0 = src[0], s1 = src[1], s2 = src[2];                                          \
                T g0 = 0, g1 = 0, g2 = 0;                                                               \
                for (int dy = dy0; dy <= dy1; dy++) {                                                   \
                    const int *restrict row_class = p->offset_class + (size_t)(dy + p->ry) * ncols + p->rx;\
                    const T *restrict g_row = g + (((size_t)b * H + y + dy) * W + x) * 4;               \
                    for (int dx = dx0; dx <= dx1; dx++) {                                               \
                        const int cls = row_class[dx];                                                  \
                        const T *restrict gp = g_row + 4 * dx;                                          \
                        const T w = wc[cls];                                                            \
                        g0 += w * gp[0];                                                                \
                        g1 += w * gp[1];                                                                \
                        g2 += w * gp[2];                                                                \
                        if (want_r) gr += dwc[cls] * (gp[3] + gp[0] * s0 + gp[1] * s1 + gp[2] * s2);    \
                    }                                                                                   \
                }                                                                                       \
                gl[0] = g0;                                                                             \
                gl[1] = g1;                                                                             \
                gl[2] = g2;                                                                             \
            } else {                                                                                    \
                for (int dy = dy0; dy <= dy1; dy++) {                                                   \
                    const int *restrict row_class = p->offset_class + (size_t)(dy + p->ry) * ncols + p->rx;\
                    const T *restrict g_row = g + (((size_t)b * H + y + dy) * W + x) * C1;              \
                    for (int dx = dx0; dx <= dx1; dx++) {                                               \
                        const int cls = row_class[dx];                                                  \
                        const T *restrict gp = g_row + (ptrdiff_t)C1 * dx;                              \
                        const T w = wc[cls];                                                            \
                        T dot = gp[C];                                                                  \
                        for (int c = 0; c < C; c++) {                                                   \
                            gl[c] += w * gp[c];                                                         \
                            dot += gp[c] * src[c];                                                      \
                        }                                                                               \
                        if (want_r) gr += dwc[cls] * dot;                                               \
                    }                                                                                   \
                }                                                                                       \
            }                                                                                           \
            if (grad_lin) for (int c = 0; c < C; c++) grad_lin[q * C + c] = gl[c];                      \
            if (grad_r) grad_r[q] = gr;                                                                 \
        }                                                                                               \
    }                                                                                                   \
}                                                                                                       \
typedef struct {                                                                                        \
    const plan_t *p;                                                                                    \
    const T *lin, *r, *g;                                                                               \
    T *out, *grad_lin, *grad_r;                                                                         \
    int b0, b1;             /* forward: whole images [b0, b1) written into out (when bands is NULL) */  \
    T **bands;              /* forward: image b0's bands band_first, band_first + band_step, ...    */  \
    int band_first, band_step, n_bands;                                                                 \
    int y0, y1;             /* backward: rows [y0, y1) of the flattened (B H) row index             */  \
    int failed;                                                                                         \
} task_##SUFFIX;                                                                                        \
                                                                                                        \
static void *forward_task_##SUFFIX(void *arg) {                                                         \
    task_##SUFFIX *t = (task_##SUFFIX *)arg;                                                            \
    const plan_t *p = t->p;                                                                             \
    T *wc = (T *)malloc(sizeof(T) * (size_t)p->n_classes);                                              \
    if (!wc) { t->failed = 1; return NULL; }                                                            \
    const size_t image = (size_t)p->H * p->W * (p->C + 1);                                              \
    if (!t->bands) {                                                                                    \
        for (int b = t->b0; b < t->b1; b++)                                                             \
            forward_rows_##SUFFIX(p, t->lin, t->r, b, 0, p->H, t->out + b * image, 0, p->H, wc);        \
    } else {                                                                                            \
        for (int i = t->band_first; i < t->n_bands; i += t->band_step) {                                \
            int y0 = i * BAND_ROWS, y1 = y0 + BAND_ROWS > p->H ? p->H : y0 + BAND_ROWS;                 \
            int o0 = y0 - p->ry < 0 ? 0 : y0 - p->ry, o1 = y1 + p->ry > p->H ? p->H : y1 + p->ry;       \
            forward_rows_##SUFFIX(p, t->lin, t->r, t->b0, y0, y1, t->bands[i], o0, o1 - o0, wc);        \
        }                                                                                               \
    }                                                                                                   \
    free(wc);                                                                                           \
    return NULL;                                                                                        \
}                                                                                                       \
                                                                                                        \
static void *backward_task_##SUFFIX(void *arg) {                                                        \
    task_##SUFFIX *t = (task_##SUFFIX *)arg;                                                            \
    const plan_t *p = t->p;                                                                             \
    T *wc = (T *)malloc(sizeof(T) * 2 * (size_t)p->n_classes);                                          \
    if (!wc) { t->failed = 1; return NULL; }                                                            \
    for (int row = t->y0; row < t->y1; row++) {                                                         \
        int b = row / p->H, y = row % p->H;                                                             \
        backward_rows_##SUFFIX(p, t->lin, t->r, t->g, b, y, y + 1, t->grad_lin, t->grad_r, wc,          \
                               wc + p->n_classes);                                                      \
    }                                                                                                   \
    free(wc);                                                                                           \
    return NULL;                                                                                        \
}                                                                                                       \
                                                                                                        \
/* run n tasks on n threads (the first on the calling thread); 0 on success */                          \
static int run_tasks_##SUFFIX(task_##SUFFIX *tasks, int n, void *(*fn)(void *)) {                       \
    pthread_t threads[MAX_THREADS];                                                                     \
    char started[MAX_THREADS];                                                                          \
    for (int i = 1; i < n; i++) started[i] = pthread_create(&threads[i], NULL, fn, &tasks[i]) == 0;     \
    fn(&tasks[0]);                                                                                      \
    for (int i = 1; i < n; i++) {                                                                       \
        if (started[i]) pthread_join(threads[i], NULL);                                                 \
        else fn(&tasks[i]); /* could not start a thread: run its share here */                          \
    }                                                                                                   \
    int failed = 0;                                                                                     \
    for (int i = 0; i < n; i++) failed |= tasks[i].failed;                                              \
    return failed;                                                                                      \
}                                                                                                       \
                                                                                                        \
static int forward_plan_##SUFFIX(const plan_t *p, const T *lin, const T *r, T *out, int n_threads) {    \
    const int B = p->B, H = p->H, W = p->W, C = p->C, ry = p->ry;                                       \
    task_##SUFFIX tasks[MAX_THREADS];                                                                   \
    if (n_threads < 1) n_threads = 1;                                                                   \
    if (n_threads > MAX_THREADS) n_threads = MAX_THREADS;                                               \
    if (H <= BAND_ROWS) {                                                                               \
        /* one band per image: whole images per thread, written straight into out */                    \
        int n = n_threads < B ? n_threads : B;                                                          \
        for (int i = 0; i < n; i++) {                                                                   \
            task_##SUFFIX t = {p, lin, r, NULL, out, NULL, NULL, (int)((long)B * i / n),                \
                               (int)((long)B * (i + 1) / n), NULL, 0, 0, 0, 0, 0, 0};                   \
            tasks[i] = t;                                                                               \
        }                                                                                               \
        return run_tasks_##SUFFIX(tasks, n, forward_task_##SUFFIX);                                     \
    }                                                                                                   \
    /* taller images, one at a time: bands of BAND_ROWS source rows, each scattered into its own        \
       buffer (its rows and the ry rows above and below), the buffers added in band order */            \
    const size_t row = (size_t)W * (C + 1);                                                             \
    const int n_bands = (H + BAND_ROWS - 1) / BAND_ROWS;                                                \
    T **bands = (T **)calloc((size_t)n_bands, sizeof(T *));                                             \
    if (!bands) return 1;                                                                               \
    int failed = 0;                                                                                     \
    for (int b = 0; b < B && !failed; b++) {                                                            \
        for (int i = 0; i < n_bands && !failed; i++) {                                                  \
            int y0 = i * BAND_ROWS, y1 = y0 + BAND_ROWS > H ? H : y0 + BAND_ROWS;                       \
            int o0 = y0 - ry < 0 ? 0 : y0 - ry, o1 = y1 + ry > H ? H : y1 + ry;                         \
            bands[i] = (T *)calloc((size_t)(o1 - o0) * row, sizeof(T));                                 \
            if (!bands[i]) failed = 1;                                                                  \
        }                                                                                               \
        int n = n_threads < n_bands ? n_threads : n_bands;                                              \
        for (int i = 0; i < n; i++) {                                                                   \
            task_##SUFFIX t = {p, lin, r, NULL, NULL, NULL, NULL, b, b + 1, bands, i, n, n_bands, 0, 0, 0};\
            tasks[i] = t;                                                                               \
        }                                                                                               \
        if (!failed) failed = run_tasks_##SUFFIX(tasks, n, forward_task_##SUFFIX);                      \
        T *image = out + (size_t)b * H * row;                                                           \
        for (int i = 0; i < n_bands; i++) {                                                             \
            if (!failed) {                                                                              \
                int y0 = i * BAND_ROWS, y1 = y0 + BAND_ROWS > H ? H : y0 + BAND_ROWS;                   \
                int o0 = y0 - ry < 0 ? 0 : y0 - ry, o1 = y1 + ry > H ? H : y1 + ry;                     \
                const T *buf = bands[i];                                                                \
                T *dst = image + (size_t)o0 * row;                                                      \
                const size_t count = (size_t)(o1 - o0) * row;                                           \
                for (size_t j = 0; j < count; j++) dst[j] += buf[j];                                    \
            }                                                                                           \
            free(bands[i]);                                                                             \
            bands[i] = NULL;                                                                            \
        }                                                                                               \
    }                                                                                                   \
    free(bands);                                                                                        \
    return failed;                                                                                      \
}                                                                                                       \
                                                                                                        \
/* out (B, H, W, C + 1), zeroed by the caller: the scatter's two sums; 0 on success, 1 out of memory,   \
   2 a channel count outside 1..MAX_CHANNELS */                                                         \
int dof_scatter_forward_##SUFFIX(const T *lin, const T *r, T *out, int B, int H, int W, int C,          \
                                 int ry, int rx, const double *class_k, const double *class_l,          \
                                 const int *class_ring, int n_classes, const int *offset_class,         \
                                 double radius_sq_offset, int n_threads) {                              \
    plan_t p;                                                                                           \
    const int rc_plan = plan_init(&p, B, H, W, C, ry, rx, class_k, class_l, class_ring, n_classes,      \
                                  offset_class, radius_sq_offset);                                      \
    if (rc_plan) return rc_plan;                                                                        \
    int rc = forward_plan_##SUFFIX(&p, lin, r, out, n_threads);                                         \
    free(p.exp_8l);                                                                                     \
    return rc;                                                                                          \
}                                                                                                       \
                                                                                                        \
static int backward_plan_##SUFFIX(const plan_t *p, const T *lin, const T *r, const T *g, T *grad_lin,     \
                                  T *grad_r, int n_threads) {                                           \
    const int rows = p->B * p->H;                                                                       \
    if (n_threads < 1) n_threads = 1;                                                                   \
    if (n_threads > rows) n_threads = rows;                                                             \
    if (n_threads > MAX_THREADS) n_threads = MAX_THREADS;                                               \
    task_##SUFFIX tasks[MAX_THREADS];                                                                   \
    for (int i = 0; i < n_threads; i++) {                                                               \
        task_##SUFFIX t = {p, lin, r, g, NULL, grad_lin, grad_r, 0, 0, NULL, 0, 0, 0,                   \
                           (int)((long)rows * i / n_threads), (int)((long)rows * (i + 1) / n_threads), 0};\
        tasks[i] = t;                                                                                   \
    }                                                                                                   \
    return run_tasks_##SUFFIX(tasks, n_threads, backward_task_##SUFFIX);                                \
}                                                                                                       \
                                                                                                        \
/* grad_lin (B, H, W, C) and grad_r (B, H, W), either NULL when not needed, from g (B, H, W, C + 1) */  \
int dof_scatter_backward_##SUFFIX(const T *lin, const T *r, const T *g, T *grad_lin, T *grad_r,         \
                                  int B, int H, int W, int C, int ry, int rx, const double *class_k,    \
                                  const double *class_l, const int *class_ring, int n_classes,          \
                                  const int *offset_class, double radius_sq_offset, int n_threads) {    \
    plan_t p;                                                                                           \
    const int rc_plan = plan_init(&p, B, H, W, C, ry, rx, class_k, class_l, class_ring, n_classes,      \
                                  offset_class, radius_sq_offset);                                      \
    if (rc_plan) return rc_plan;                                                                        \
    int rc = backward_plan_##SUFFIX(&p, lin, r, g, grad_lin, grad_r, n_threads);                        \
    free(p.exp_8l);                                                                                     \
    return rc;                                                                                          \
}                                                                                                       \
                                                                                                        \
/* The whole op (scatter.py's scatter_defocus) in one call: lin = radiance^gamma (radiance clamped at   \
 * lin_floor first when gamma < 1), r = |S|, acc = the two sums (zeroed here), and                      \
 * out = max(num / den, root_floor)^(1 / gamma) (no clamp for gamma == 1): the power, the sums and the  \
 * root without a tensor operation between them. lin, r and acc are kept for the backward. */           \
int dof_defocus_forward_##SUFFIX(const T *radiance, const T *S, T *lin, T *r, T *acc, T *out,           \
                                 double gamma, double lin_floor, double root_floor,                     \
                                 int B, int H, int W, int C, int ry, int rx, const double *class_k,     \
                                 const double *class_l, const int *class_ring, int n_classes,           \
                                 const int *offset_class, double radius_sq_offset, int n_threads) {     \
    plan_t p;                                                                                           \
    const int rc_plan = plan_init(&p, B, H, W, C, ry, rx, class_k, class_l, class_ring, n_classes,      \
                                  offset_class, radius_sq_offset);                                      \
    if (rc_plan) return rc_plan;                                                                        \
    const size_t pixels = (size_t)B * H * W, n = pixels * C;                                            \
    const T g = (T)gamma, lf = (T)lin_floor, rf = (T)root_floor, inv_g = (T)(1.0 / gamma);              \
    for (size_t i = 0; i < n; i++) {                                                                    \
        const T x = radiance[i];                                                                        \
        lin[i] = gamma == 1.0 ? x : gamma == 2.0 ? x * x : gamma < 1.0 ? POW(x > lf ? x : lf, g) : POW(x, g);\
    }                                                                                                   \
    for (size_t i = 0; i < pixels; i++) r[i] = FABS(S[i]);                                              \
    memset(acc, 0, sizeof(T) * pixels * (size_t)(C + 1));                                              \
    int rc = forward_plan_##SUFFIX(&p, lin, r, acc, n_threads);                                         \
    free(p.exp_8l);                                                                                     \
    if (rc) return rc;                                                                                  \
    for (size_t i = 0; i < pixels; i++) {                                                               \
        const T *a = acc + i * (size_t)(C + 1);                                                         \
        const T den = a[C];                                                                             \
        for (int c = 0; c < C; c++) {                                                                   \
            const T x = a[c] / den;                                                                     \
            out[i * C + c] = gamma == 1.0 ? x : gamma == 2.0 ? SQRT(x > rf ? x : rf) : POW(x > rf ? x : rf, inv_g);\
        }                                                                                               \
    }                                                                                                   \
    return 0;                                                                                           \
}                                                                                                       \
                                                                                                        \
/* Gradients of dof_defocus_forward (its inputs and what it kept, out its output): grad_radiance        \
 * (B, H, W, C) and grad_S (B, H, W), either NULL when not needed, from grad_out (B, H, W, C); g_acc a   \
 * (B, H, W, C + 1) work buffer. The clamps pass no gradient below their floor (as torch's clamp_min);  \
 * d|S|/dS = sign(S), 0 at 0 (as torch's abs). */                                                      \
int dof_defocus_backward_##SUFFIX(const T *radiance, const T *S, const T *lin, const T *r,              \
                                  const T *acc, const T *out, const T *grad_out, T *g_acc,              \
                                  T *grad_radiance, T *grad_S, double gamma, double lin_floor,          \
                                  double root_floor, int B, int H, int W, int C, int ry, int rx,        \
                                  const double *class_k, const double *class_l, const int *class_ring,  \
                                  int n_classes, const int *offset_class, double radius_sq_offset,      \
                                  int n_threads) {                                                      \
    plan_t p;                                                                                           \
    const int rc_plan = plan_init(&p, B, H, W, C, ry, rx, class_k, class_l, class_ring, n_classes,      \
                                  offset_class, radius_sq_offset);                                      \
    if (rc_plan) return rc_plan;                                                                        \
    const size_t pixels = (size_t)B * H * W, n = pixels * C;                                            \
    const T g = (T)gamma, lf = (T)lin_floor, rf = (T)root_floor;                                        \
    /* d out / d num_c = y'(x_c) / den, d out / d den = -sum_c y'(x_c) x_c / den, x_c = num_c / den */  \
    for (size_t i = 0; i < pixels; i++) {                                                               \
        const T *a = acc + i * (size_t)(C + 1);                                                         \
        T *ga = g_acc + i * (size_t)(C + 1);                                                            \
        const T den = a[C];                                                                             \
        T g_den = 0;                                                                                    \
        for (int c = 0; c < C; c++) {                                                                   \
            const T x = a[c] / den, go = grad_out[i * C + c];                                           \
            /* y = x^(1/gamma): y' = y / (gamma x), x >= rf > 0 where the clamp passes a gradient */    \
            const T gx = gamma == 1.0 ? go : (x >= rf ? go * out[i * C + c] / (g * x) : (T)0);          \
            ga[c] = gx / den;                                                                           \
            g_den -= gx * x;                                                                            \
        }                                                                                               \
        ga[C] = g_den / den;                                                                            \
    }                                                                                                   \
    int rc = backward_plan_##SUFFIX(&p, lin, r, g_acc, grad_radiance, grad_S, n_threads);               \
    free(p.exp_8l);                                                                                     \
    if (rc) return rc;                                                                                  \
    if (grad_radiance) {                                                                                \
        for (size_t i = 0; i < n; i++) {                                                                \
            const T x = radiance[i];                                                                    \
            /* d lin / d radiance: gamma x^(gamma - 1); 0 below the clamp of gamma < 1 */               \
            const T d = gamma == 1.0 ? (T)1 : gamma == 2.0 ? (T)2 * x                                   \
                      : gamma < 1.0 ? (x >= lf ? g * POW(x, g - (T)1) : (T)0) : g * POW(x, g - (T)1);   \
            grad_radiance[i] *= d;                                                                      \
        }                                                                                               \
    }                                                                                                   \
    if (grad_S) {                                                                                       \
        for (size_t i = 0; i < pixels; i++) grad_S[i] *= S[i] > 0 ? (T)1 : S[i] < 0 ? (T)-1 : (T)0;     \
    }                                                                                                   \
    return 0;                                                                                           \
}

DEFINE_KERNELS(float, f32, expf, powf, sqrtf, fabsf)
DEFINE_KERNELS(double, f64, exp, pow, sqrt, fabs)

/* the largest channel count the backward's per-source accumulator holds */
int dof_scatter_max_channels(void) { return MAX_CHANNELS; }
