/* The master's hot loop in C: a chunk of communication steps over FMU slaves, from a fixed plan.
 *
 * l1fmu.cosim.steploop builds the plan from the Master's index tables (cosim/master.py) and
 * calls l1fmu_steps() between events, recording checkpoints and progress reports; Python keeps
 * everything else (initialisation, events, signals, errors). The loop does exactly what the
 * Master's Python loop does, call for call and value for value, so the two give the same bits:
 *
 *   per step k, per slave i in the Gauss-Seidel order (Jacobi: all gathers, then all steps):
 *     if k % m_i == 0: inputs = start values, then connected outputs (factor * output + offset
 *                      where the slave has a transformed connection), then overrides, then
 *                      biases; fmi2SetReal(inputs); fmi2DoStep(t_k, m_i h)
 *     if (k+1) % m_i == 0: fmi2GetReal of every output anyone reads (at recorded steps and for
 *                      multi-rate slaves) or of the hot ones only, each checked finite
 *   then the full-rate columns of row k+1 and, every `decimation` steps, a recorded row.
 *
 * On a status worse than fmi2Warning, or a non-finite output, it stops and says where
 * (step, slave, call, status); Python then raises the same error as its own loop would.
 * With `timed`, time spent inside each kind of FMI call is added to times[0..2] (setReal,
 * doStep, getReal); the clock is read twice a call, so it is left alone otherwise.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <time.h>

typedef int (*set_real_fn)(void *, const uint32_t *, size_t, const double *);
typedef int (*get_real_fn)(void *, const uint32_t *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);

enum { CALL_SET_REAL = 1, CALL_DO_STEP = 2, CALL_GET_REAL = 3, CALL_NON_FINITE = 4 };

/* One slave's part of the plan (mirrored by l1fmu.cosim.steploop.SlavePlan). */
typedef struct {
    void *component;
    set_real_fn set_real;
    do_step_fn do_step;
    get_real_fn get_real;
    int64_t multiple;
    const uint32_t *in_vr;     /* its inputs, in_n of them */
    int64_t in_n;
    double *in_val;            /* the values set, in the same order */
    const double *in_start;    /* start values (unconnected inputs keep them) */
    const int64_t *in_source;  /* per input: index into the shared outputs array, or -1 */
    const double *in_factor;   /* per input: the connection's factor and offset, or NULL */
    const double *in_offset;   /* (both) where no connection into this slave transforms */
    const uint8_t *override_on;
    const double *override_value;
    const uint8_t *bias_on;
    const double *bias_value;
    const uint32_t *out_vr;    /* every output anyone reads, out_n of them */
    int64_t out_n;
    double *out_val;           /* this slave's block of the shared outputs array */
    const uint32_t *hot_vr;    /* the outputs read at every step, hot_n of them */
    int64_t hot_n;
    const int64_t *hot_slot;   /* their places in out_val */
    double *hot_val;           /* scratch, hot_n long */
} SlavePlan;

typedef struct {
    int64_t n_slaves;
    SlavePlan *slaves;
    const int64_t *order;      /* Gauss-Seidel order, n_slaves long */
    int64_t jacobi;
    double start, h;
    int64_t decimation;
    const double *outputs;     /* the shared outputs array (every slave's out_val) */
    int64_t n_full;            /* full-rate columns: outputs[full_source[j]] */
    const int64_t *full_source;
    double *full;              /* (n_steps + 1) x n_full */
    int64_t n_record;          /* recorded columns: outputs[record_source[j]] */
    const int64_t *record_source;
    double *data;              /* n_rows x n_record */
    int64_t timed;             /* 1: add the time inside each kind of call to times */
    double times[3];
} Plan;

/* Where a chunk stopped early. */
typedef struct {
    int64_t step, slave, call, status;
} Stop;

/* The monotonic clock (s) where the plan is timed, else 0. */
static double now_s(const Plan *plan) {
    if (!plan->timed)
        return 0.0;
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int gather_and_set(Plan *plan, SlavePlan *s) {
    if (s->in_n == 0)
        return 0;
    for (int64_t q = 0; q < s->in_n; q++) {
        double v = s->in_start[q];
        if (s->in_source[q] >= 0) {
            v = plan->outputs[s->in_source[q]];
            if (s->in_factor != NULL) /* the Master's Python loop computes the same */
                v = s->in_factor[q] * v + s->in_offset[q];
        }
        if (s->override_on[q])
            v = s->override_value[q];
        if (s->bias_on[q])
            v += s->bias_value[q];
        s->in_val[q] = v;
    }
    double t0 = now_s(plan);
    int status = s->set_real(s->component, s->in_vr, (size_t)s->in_n, s->in_val);
    plan->times[0] += now_s(plan) - t0;
    return status > 1 ? status : 0;
}

static int step(Plan *plan, SlavePlan *s, double t) {
    double t0 = now_s(plan);
    int status = s->do_step(s->component, t, (double)s->multiple * plan->h, 1);
    plan->times[1] += now_s(plan) - t0;
    return status > 1 ? status : 0;
}

/* Refresh a slave's outputs: 0, a status (> 1), or -1 for a non-finite value. */
static int refresh(Plan *plan, SlavePlan *s, int everything) {
    const uint32_t *vr = everything ? s->out_vr : s->hot_vr;
    int64_t n = everything ? s->out_n : s->hot_n;
    double *dest = everything ? s->out_val : s->hot_val;
    if (n == 0)
        return 0;
    double t0 = now_s(plan);
    int status = s->get_real(s->component, vr, (size_t)n, dest);
    plan->times[2] += now_s(plan) - t0;
    if (status > 1)
        return status;
    double check = 0.0;
    for (int64_t j = 0; j < n; j++)
        check += dest[j] * 0.0;
    if (check != 0.0)
        return -1;
    if (!everything)
        for (int64_t j = 0; j < n; j++)
            s->out_val[s->hot_slot[j]] = s->hot_val[j];
    return 0;
}

#define FAIL(i, what, st)                                                    \
    do {                                                                     \
        stop->step = k;                                                      \
        stop->slave = (i);                                                   \
        stop->call = (st) < 0 ? CALL_NON_FINITE : (what);                    \
        stop->status = (st);                                                 \
        return k;                                                            \
    } while (0)

/* Steps k0 .. k1 - 1; returns the first step not completed (k1 on success, *stop then unset). */
__attribute__((visibility("default"))) int64_t l1fmu_steps(Plan *plan, int64_t k0, int64_t k1,
                                                           int64_t first_row, Stop *stop) {
    int64_t row = first_row;
    for (int64_t k = k0; k < k1; k++) {
        double t = plan->start + (double)k * plan->h;
        int record_step = (k + 1) % plan->decimation == 0;
        int rc;
        if (plan->jacobi) {
            for (int64_t i = 0; i < plan->n_slaves; i++)
                if (k % plan->slaves[i].multiple == 0 && (rc = gather_and_set(plan, &plan->slaves[i])))
                    FAIL(i, CALL_SET_REAL, rc);
            for (int64_t i = 0; i < plan->n_slaves; i++)
                if (k % plan->slaves[i].multiple == 0 && (rc = step(plan, &plan->slaves[i], t)))
                    FAIL(i, CALL_DO_STEP, rc);
            for (int64_t i = 0; i < plan->n_slaves; i++) {
                SlavePlan *s = &plan->slaves[i];
                if ((k + 1) % s->multiple == 0 &&
                    (rc = refresh(plan, s, record_step || s->multiple > 1)))
                    FAIL(i, CALL_GET_REAL, rc);
            }
        } else {
            for (int64_t o = 0; o < plan->n_slaves; o++) {
                int64_t i = plan->order[o];
                SlavePlan *s = &plan->slaves[i];
                if (k % s->multiple == 0) {
                    if ((rc = gather_and_set(plan, s)))
                        FAIL(i, CALL_SET_REAL, rc);
                    if ((rc = step(plan, s, t)))
                        FAIL(i, CALL_DO_STEP, rc);
                }
                if ((k + 1) % s->multiple == 0 &&
                    (rc = refresh(plan, s, record_step || s->multiple > 1)))
                    FAIL(i, CALL_GET_REAL, rc);
            }
        }
        double *full_row = plan->full + (k + 1) * plan->n_full;
        for (int64_t j = 0; j < plan->n_full; j++)
            full_row[j] = plan->outputs[plan->full_source[j]];
        if (record_step) {
            double *data_row = plan->data + row * plan->n_record;
            for (int64_t j = 0; j < plan->n_record; j++)
                data_row[j] = plan->outputs[plan->record_source[j]];
            row++;
        }
    }
    return k1;
}

/* ---- FMI 3.0 slaves --------------------------------------------------------------------------
 *
 * An FMI 3.0 co-simulation FMU runs in the loop above unchanged: its SlavePlan's component is a
 * Fmi3Slave and its set_real, get_real and do_step are the three functions below, which have the
 * FMI 2 signatures and call fmi3SetFloat64, fmi3GetFloat64 and fmi3DoStep. l1fmu.cosim.fmu's
 * FmuSlave calls the same three functions from Python, so both loops make the same FMU calls.
 *
 * The master addresses scalars by key (one per element of every variable, see
 * l1fmu.cosim.fmu); FMI 3.0 addresses a variable by value reference and gets or sets all of an
 * array's elements at once. So every Float64 element's last value is kept in values[]: a set
 * writes the given elements there and sets each variable they belong to whole; a get gets each
 * variable whole and picks the elements asked for.
 */
#include <stdbool.h>

typedef int (*fmi3_set_float64_fn)(void *, const uint32_t *, size_t, const double *, size_t);
typedef int (*fmi3_get_float64_fn)(void *, const uint32_t *, size_t, double *, size_t);
typedef int (*fmi3_do_step_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);

/* Returned by l1fmu_fmi3_do_step when the FMU asks to end the simulation (terminateSimulation,
 * or an early return, which l1fmu does not allow) with a status of OK or Warning. */
#define FMI3_TERMINATE 16

/* One FMI 3.0 instance (mirrored by l1fmu.cosim.steploop.Fmi3Slave). */
typedef struct {
    void *instance;
    fmi3_set_float64_fn set_float64;
    fmi3_get_float64_fn get_float64;
    fmi3_do_step_fn do_step;
    const int64_t *key_var;    /* per key: its Float64 variable (index into var_*) */
    const int64_t *key_slot;   /* per key: its place in values */
    const uint32_t *var_vr;    /* per Float64 variable: its value reference */
    const int64_t *var_first;  /* its first element's place in values */
    const int64_t *var_size;   /* its number of elements */
    double *values;            /* the last value set or got of every Float64 element */
    uint8_t *listed;           /* scratch: per variable, whether call_var has it (all 0 between calls) */
    int64_t *call_var;         /* scratch: the variables of one call, in order */
    uint32_t *call_vr;         /* scratch: their value references */
    double *call_values;       /* scratch: their elements, one variable after the other */
    double last_successful_time; /* fmi3DoStep's out-argument of the last step */
    int64_t early_return;      /* of the last step: 1 terminateSimulation, 2 earlyReturn */
} Fmi3Slave;

/* The variables of keys[0..n-1] into call_var/call_vr; returns how many, *n_values their size. */
static size_t fmi3_variables(Fmi3Slave *a, const uint32_t *keys, size_t n, size_t *n_values) {
    size_t nv = 0, total = 0;
    for (size_t j = 0; j < n; j++) {
        int64_t v = a->key_var[keys[j]];
        if (!a->listed[v]) {
            a->listed[v] = 1;
            a->call_var[nv] = v;
            a->call_vr[nv++] = a->var_vr[v];
            total += (size_t)a->var_size[v];
        }
    }
    for (size_t c = 0; c < nv; c++)
        a->listed[a->call_var[c]] = 0;
    *n_values = total;
    return nv;
}

/* Copy the listed variables' elements between values[] and call_values (to_call: towards it). */
static void fmi3_copy(Fmi3Slave *a, size_t nv, int to_call) {
    double *packed = a->call_values;
    for (size_t c = 0; c < nv; c++) {
        int64_t v = a->call_var[c];
        double *own = a->values + a->var_first[v];
        for (int64_t e = 0; e < a->var_size[v]; e++)
            if (to_call)
                packed[e] = own[e];
            else
                own[e] = packed[e];
        packed += a->var_size[v];
    }
}

__attribute__((visibility("default"))) int l1fmu_fmi3_set_real(void *slave, const uint32_t *keys,
                                                               size_t n, const double *vals) {
    Fmi3Slave *a = slave;
    for (size_t j = 0; j < n; j++)
        a->values[a->key_slot[keys[j]]] = vals[j];
    size_t n_values;
    size_t nv = fmi3_variables(a, keys, n, &n_values);
    fmi3_copy(a, nv, 1);
    return a->set_float64(a->instance, a->call_vr, nv, a->call_values, n_values);
}

__attribute__((visibility("default"))) int l1fmu_fmi3_get_real(void *slave, const uint32_t *keys,
                                                               size_t n, double *vals) {
    Fmi3Slave *a = slave;
    size_t n_values;
    size_t nv = fmi3_variables(a, keys, n, &n_values);
    int status = a->get_float64(a->instance, a->call_vr, nv, a->call_values, n_values);
    if (status > 1)
        return status;
    fmi3_copy(a, nv, 0);
    for (size_t j = 0; j < n; j++)
        vals[j] = a->values[a->key_slot[keys[j]]];
    return status;
}

__attribute__((visibility("default"))) int l1fmu_fmi3_do_step(void *slave, double t, double h,
                                                              int no_set_state_before) {
    Fmi3Slave *a = slave;
    bool event = false, terminate = false, early = false;
    int status = a->do_step(a->instance, t, h, no_set_state_before != 0, &event, &terminate,
                            &early, &a->last_successful_time);
    a->early_return = terminate ? 1 : early ? 2 : 0;
    if (status <= 1 && a->early_return)
        return FMI3_TERMINATE;
    return status;
}

/* ---- in-process components -------------------------------------------------------------------
 *
 * An l1fmu component stepped in-process (l1fmu.cosim.slave.DirectSlave) runs in the loop above
 * without FMI: its SlavePlan's component is a KernelSlave and its calls are the three functions
 * below, with the FMI 2 signatures. They work on the component's own buffers (values, x, p) and
 * call its kernel, the C callback every FMU's native data plane calls; the Python loop calls the
 * same kernel through numba's dispatcher, so both loops give the same bits.
 *
 * Whatever the kernel does not decide is handed to the Python side (`python`), which does what
 * DirectSlave.do_step does and returns the FMI status: a step that cannot start (h not positive
 * and finite, an input not finite: Python refuses it with its message), a step the kernel needs
 * Python for (STATUS_NEEDS_PREPARATION: new matrices for another h, a first violation to log;
 * the kernel changed nothing then) and a kernel failure (its status, for Python to report).
 */
typedef int32_t (*kernel_fn)(double, double, double *, int64_t, double *, int64_t, double *,
                             int64_t);
/* The Python side: kernel_status 0 steps from t by h in Python, > 0 reports that failure. */
typedef int (*python_step_fn)(double t, double h, int32_t kernel_status);

#define STATUS_NEEDS_PREPARATION (-1) /* l1fmu.components.kernel */

/* One in-process component (mirrored by l1fmu.cosim.steploop.KernelSlave). */
typedef struct {
    double *values;            /* every Real variable */
    int64_t n_values;
    double *x;                 /* internal state */
    int64_t n_x;
    double *p;                 /* the kernel's derived parameters */
    int64_t n_p;
    double *clock;             /* clock[0]: the component's time (s) */
    const int64_t *offset;     /* per value reference: its place in values */
    const int64_t *inputs;     /* places of the Real inputs, n_inputs of them */
    int64_t n_inputs;
    kernel_fn kernel;
    python_step_fn python;
} KernelSlave;

__attribute__((visibility("default"))) int l1fmu_kernel_set_real(void *slave, const uint32_t *vr,
                                                                 size_t n, const double *vals) {
    KernelSlave *a = slave;
    for (size_t j = 0; j < n; j++)
        a->values[a->offset[vr[j]]] = vals[j];
    return 0;
}

__attribute__((visibility("default"))) int l1fmu_kernel_get_real(void *slave, const uint32_t *vr,
                                                                 size_t n, double *vals) {
    KernelSlave *a = slave;
    for (size_t j = 0; j < n; j++)
        vals[j] = a->values[a->offset[vr[j]]];
    return 0;
}

__attribute__((visibility("default"))) int l1fmu_kernel_do_step(void *slave, double t, double h,
                                                                int no_set_state_before) {
    KernelSlave *a = slave;
    (void)no_set_state_before;
    int ready = h > 0.0 && isfinite(h);
    for (int64_t k = 0; ready && k < a->n_inputs; k++)
        ready = isfinite(a->values[a->inputs[k]]);
    int32_t status = STATUS_NEEDS_PREPARATION;
    if (ready)
        status = a->kernel(t, h, a->values, a->n_values, a->x, a->n_x, a->p, a->n_p);
    if (status == 0) {
        a->clock[0] = t + h;
        return 0;
    }
    return a->python(t, h, status < 0 ? 0 : status);
}

/* ---- a scenario FMU's doStep without Python --------------------------------------------------
 *
 * The scenario FMU (l1fmu.cosim.scenario_fmu) registers l1fmu_handoff_step with its native layer
 * as its kernel, with a Handoff as its x buffer: a doStep of H = m h runs the master's steps
 * k .. k+m-1 through l1fmu_steps and copies the exposed outputs into the FMU's values, with no
 * Python and no GIL (the layer has checked t against the FMU's time and the stop limit).
 *
 * Everything else returns STATUS_NEEDS_PREPARATION, so the layer hands the call to Python (the
 * master: Master.catch_up, then its own checks and events), having changed nothing: H not a
 * whole multiple of h (the master's own test, with its tolerance), or an event or the stop time
 * within [k, k+m) (`limit`, kept by the master). A chunk that stops early on a failure leaves
 * the state at the failing step with `failed` set, for the master to report in the same call.
 *
 * Between recorded points the loop fetches only the outputs someone reads at every step; before
 * publishing, every output of each slave stepping at the base step is fetched once more
 * (Master.current does the same in Python); a slower slave's are those it published last.
 */

/* Mirrored by l1fmu.cosim.steploop.Handoff; the master writes k, row and limit after each of
 * its calls and reads k, row and failed back (Master.catch_up). */
typedef struct {
    Plan *plan;
    Stop *stop;
    int64_t k;                   /* the master's step index */
    int64_t row;                 /* its next recorded row */
    int64_t limit;               /* no step k' >= limit here: the next event's step, or the stop */
    int64_t failed;              /* the last call stopped early (stop says where): 1 in a
                                    step, 2 in the fetch of every output after its steps */
    double tolerance;            /* l1fmu.timegrid.TIME_TOLERANCE */
    const int64_t *publish_from; /* per exposed output: its index in plan->outputs */
    const int64_t *publish_to;   /* its place in the FMU's values */
    int64_t n_publish;
} Handoff;

__attribute__((visibility("default"))) int32_t l1fmu_handoff_step(double t, double H,
                                                                  double *values,
                                                                  int64_t n_values, double *x,
                                                                  int64_t n_x, double *p,
                                                                  int64_t n_p) {
    Handoff *s = (Handoff *)(void *)x;
    Plan *plan = s->plan;
    (void)t, (void)n_values, (void)n_x, (void)p, (void)n_p;
    double m_real = H / plan->h;
    if (s->failed || !(m_real >= 0.5) || m_real > 1e15)
        return STATUS_NEEDS_PREPARATION;
    int64_t m = (int64_t)llround(m_real);
    if (fabs((double)m * plan->h - H) > s->tolerance * fmax(plan->h, fabs(H)) ||
        s->k + m > s->limit)
        return STATUS_NEEDS_PREPARATION;
    int64_t k0 = s->k, end = k0 + m;
    int64_t reached = l1fmu_steps(plan, k0, end, s->row, s->stop);
    s->row += reached / plan->decimation - k0 / plan->decimation;
    s->k = reached;
    if (reached < end) {
        s->failed = 1;
        return STATUS_NEEDS_PREPARATION;
    }
    for (int64_t i = 0; i < plan->n_slaves; i++) {
        int rc;
        if (plan->slaves[i].multiple == 1 && (rc = refresh(plan, &plan->slaves[i], 1))) {
            s->stop->step = end - 1;
            s->stop->slave = i;
            s->stop->call = rc < 0 ? CALL_NON_FINITE : CALL_GET_REAL;
            s->stop->status = rc;
            s->failed = 2;
            return STATUS_NEEDS_PREPARATION;
        }
    }
    for (int64_t j = 0; j < s->n_publish; j++)
        values[s->publish_to[j]] = plan->outputs[s->publish_from[j]];
    return 0;
}
