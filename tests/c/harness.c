/* Test harness: load an FMU binary with dlopen and exercise it directly (no importer).
 *
 *   harness <binary.so> <fmi 2|3> <token> <vr_in1> <vr_in2> <vr_out> <vr_L1> <vr_other> <other_bad> <mode> [n]
 *
 * vr_other is a parameter with a bounded range (a gain of the controller, e of the plant)
 * and other_bad a value outside it.  mode:
 *   cycles  100 x (instantiate three instances, initialize, step interleaved, compare with a
 *           single-instance run, save/restore/serialize the FMU state, free)
 *   bad     bad inputs and illegal call sequences: each must return an error status with a
 *           log message naming the variable (the checks print "ok" / "FAIL")
 *   overflow  parameters and inputs at the edge of double precision (L1 = 1e308, inputs
 *           1e300): every call either returns an error status with a message (a variable
 *           that is not finite is named), or OK with every Real variable finite (never OK
 *           with NaN or inf)
 *   bench n time n steps (set input, doStep, get output) and print ns per step
 * Exit status 0 when every check passed.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#if FMI_VERSION == 3
#include "fmi3FunctionTypes.h"
typedef fmi3Instance Inst;
typedef fmi3ValueReference VR;
#define OKST fmi3OK
#define ERRST fmi3Error
#else
#include "fmi2FunctionTypes.h"
typedef fmi2Component Inst;
typedef fmi2ValueReference VR;
#define OKST fmi2OK
#define ERRST fmi2Error
#endif

static char last_msg[2048];
static int n_msgs = 0;
static int failures = 0;

#if FMI_VERSION == 3
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env; (void)status; (void)category;
    snprintf(last_msg, sizeof(last_msg), "%s", message);
    ++n_msgs;
}
#else
static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env; (void)name; (void)status; (void)category;
    snprintf(last_msg, sizeof(last_msg), "%s", message);
    ++n_msgs;
}
static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
#endif

static void *lib;
static const char *token;
static VR vr_in[2], vr_out, vr_L1, vr_other;
static double other_bad;

#define LOAD(name) name##TYPE *name = (name##TYPE *)dlsym(lib, #name)

#if FMI_VERSION == 3
static fmi3InstantiateCoSimulationTYPE *instantiateCS;
static fmi3FreeInstanceTYPE *freeInstance;
static fmi3EnterInitializationModeTYPE *enterInit;
static fmi3ExitInitializationModeTYPE *exitInit;
static fmi3SetFloat64TYPE *setReal;
static fmi3GetFloat64TYPE *getReal;
static fmi3DoStepTYPE *doStepF;
static fmi3GetFMUStateTYPE *getState;
static fmi3SetFMUStateTYPE *setState;
static fmi3FreeFMUStateTYPE *freeState;
static fmi3SerializedFMUStateSizeTYPE *serSize;
static fmi3SerializeFMUStateTYPE *serialize;
static fmi3DeserializeFMUStateTYPE *deserialize;
static fmi3TerminateTYPE *terminate_;
static fmi3SetInt32TYPE *setInt;

static Inst inst_new(const char *name, const char *tok) {
    return instantiateCS(name, tok, NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger, NULL);
}
static int init(Inst c) { return enterInit(c, fmi3False, 0, 0.0, fmi3False, 0) != OKST; }
static int set1(Inst c, VR vr, double v) { return setReal(c, &vr, 1, &v, 1); }
static int get1(Inst c, VR vr, double *v) { return getReal(c, &vr, 1, v, 1); }
static int seti(Inst c, VR vr, int v) { fmi3Int32 x = v; return setInt(c, &vr, 1, &x, 1); }
static int step(Inst c, double t, double h) {
    fmi3Boolean a, b, e;
    fmi3Float64 last;
    return doStepF(c, t, h, fmi3True, &a, &b, &e, &last);
}
#else
static fmi2InstantiateTYPE *instantiate2;
static fmi2FreeInstanceTYPE *freeInstance;
static fmi2SetupExperimentTYPE *setup;
static fmi2EnterInitializationModeTYPE *enterInit;
static fmi2ExitInitializationModeTYPE *exitInit;
static fmi2SetRealTYPE *setReal;
static fmi2GetRealTYPE *getReal;
static fmi2DoStepTYPE *doStepF;
static fmi2GetFMUstateTYPE *getState;
static fmi2SetFMUstateTYPE *setState;
static fmi2FreeFMUstateTYPE *freeState;
static fmi2SerializedFMUstateSizeTYPE *serSize;
static fmi2SerializeFMUstateTYPE *serialize;
static fmi2DeSerializeFMUstateTYPE *deserialize;
static fmi2TerminateTYPE *terminate_;
static fmi2SetIntegerTYPE *setInt;

static Inst inst_new(const char *name, const char *tok) {
    return instantiate2(name, fmi2CoSimulation, tok, NULL, &callbacks, fmi2False, fmi2False);
}
static int init(Inst c) { return setup(c, fmi2False, 0, 0.0, fmi2False, 0) != OKST || enterInit(c) != OKST; }
static int set1(Inst c, VR vr, double v) { return setReal(c, &vr, 1, &v); }
static int get1(Inst c, VR vr, double *v) { return getReal(c, &vr, 1, v); }
static int seti(Inst c, VR vr, int v) { fmi2Integer x = v; return setInt(c, &vr, 1, &x); }
static int step(Inst c, double t, double h) { return doStepF(c, t, h, fmi2True); }
#endif

static void load(void) {
#if FMI_VERSION == 3
    instantiateCS = dlsym(lib, "fmi3InstantiateCoSimulation");
    freeInstance = dlsym(lib, "fmi3FreeInstance");
    enterInit = dlsym(lib, "fmi3EnterInitializationMode");
    exitInit = dlsym(lib, "fmi3ExitInitializationMode");
    setReal = dlsym(lib, "fmi3SetFloat64");
    getReal = dlsym(lib, "fmi3GetFloat64");
    doStepF = dlsym(lib, "fmi3DoStep");
    getState = dlsym(lib, "fmi3GetFMUState");
    setState = dlsym(lib, "fmi3SetFMUState");
    freeState = dlsym(lib, "fmi3FreeFMUState");
    serSize = dlsym(lib, "fmi3SerializedFMUStateSize");
    serialize = dlsym(lib, "fmi3SerializeFMUState");
    deserialize = dlsym(lib, "fmi3DeserializeFMUState");
    terminate_ = dlsym(lib, "fmi3Terminate");
    setInt = dlsym(lib, "fmi3SetInt32");
    if (!instantiateCS || !deserialize || !terminate_) { fprintf(stderr, "missing FMI 3 symbols\n"); exit(2); }
#else
    instantiate2 = dlsym(lib, "fmi2Instantiate");
    freeInstance = dlsym(lib, "fmi2FreeInstance");
    setup = dlsym(lib, "fmi2SetupExperiment");
    enterInit = dlsym(lib, "fmi2EnterInitializationMode");
    exitInit = dlsym(lib, "fmi2ExitInitializationMode");
    setReal = dlsym(lib, "fmi2SetReal");
    getReal = dlsym(lib, "fmi2GetReal");
    doStepF = dlsym(lib, "fmi2DoStep");
    getState = dlsym(lib, "fmi2GetFMUstate");
    setState = dlsym(lib, "fmi2SetFMUstate");
    freeState = dlsym(lib, "fmi2FreeFMUstate");
    serSize = dlsym(lib, "fmi2SerializedFMUstateSize");
    serialize = dlsym(lib, "fmi2SerializeFMUstate");
    deserialize = dlsym(lib, "fmi2DeSerializeFMUstate");
    terminate_ = dlsym(lib, "fmi2Terminate");
    setInt = dlsym(lib, "fmi2SetInteger");
    if (!instantiate2 || !deserialize || !terminate_) { fprintf(stderr, "missing FMI 2 symbols\n"); exit(2); }
#endif
}

static void check(int cond, const char *what) {
    printf("%s %s\n", cond ? "ok  " : "FAIL", what);
    if (!cond) ++failures;
}

/* expect an error status and a log message containing every needle */
static void expect_error(int status, const char *what, const char *n1, const char *n2) {
    int ok = status == ERRST && strstr(last_msg, n1) && (!n2 || strstr(last_msg, n2));
    printf("%s %s -> status %d, log: %s\n", ok ? "ok  " : "FAIL", what, status, last_msg);
    if (!ok) ++failures;
    last_msg[0] = '\0';
}

/* a started instance with a distinct input (k = 0, 1, 2) */
static Inst started(const char *name, int k) {
    (void)k;
    Inst c = inst_new(name, token);
    if (!c) return NULL;
    if (init(c) || exitInit(c) != OKST) {
        freeInstance(c);
        return NULL;
    }
    return c;
}

static double input_of(int k, int n) { return 0.1 * (k + 1) * sin(0.3 * n + k); }

/* n steps of h with input depending on (k, step); returns the output at the end */
static int run_steps(Inst c, int k, int n0, int n, double h, double *out) {
    for (int i = n0; i < n0 + n; ++i) {
        if (set1(c, vr_in[0], input_of(k, i)) != OKST) return 1;
        if (set1(c, vr_in[1], 0.5 * input_of(k, i)) != OKST) return 1;
        if (step(c, i * h, h) != OKST) return 1;
    }
    return get1(c, vr_out, out) != OKST;
}

static int cycles(void) {
    const int N = 20;
    const double h = 0.05;
    double ref[3];
    for (int k = 0; k < 3; ++k) {
        Inst c = started("ref", k);
        if (!c || run_steps(c, k, 0, N, h, &ref[k])) { check(0, "reference run"); return 1; }
        freeInstance(c);
    }
    int mismatches = 0, state_bad = 0;
    for (int cycle = 0; cycle < 100; ++cycle) {
        Inst c[3];
        for (int k = 0; k < 3; ++k) {
            char name[32];
            snprintf(name, sizeof(name), "inst%d", k);
            c[k] = started(name, k);
            if (!c[k]) { check(0, "instantiate/initialize"); return 1; }
        }
        double out[3];
        for (int i = 0; i < N; i += 5) /* interleaved: 5 steps each in turn */
            for (int k = 0; k < 3; ++k)
                if (run_steps(c[k], k, i, 5, h, &out[k])) { check(0, "step"); return 1; }
        for (int k = 0; k < 3; ++k)
            if (out[k] != ref[k]) ++mismatches;
        /* FMU state: save, step, restore, step again: same result; serialized too */
        void *s = NULL;
        getState(c[0], (void *)&s);
        double a, b, d;
        run_steps(c[0], 0, N, 3, h, &a);
        setState(c[0], s);
        run_steps(c[0], 0, N, 3, h, &b);
        size_t sz = 0;
        serSize(c[0], s, &sz);
        char *bytes = malloc(sz);
        serialize(c[0], s, (void *)bytes, sz);
        void *s2 = NULL;
        deserialize(c[1], (const void *)bytes, sz, (void *)&s2);
        setState(c[1], s2);
        run_steps(c[1], 0, N, 3, h, &d);
        if (a != b || a != d) ++state_bad;
        free(bytes);
        freeState(c[0], (void *)&s);
        freeState(c[1], (void *)&s2);
        for (int k = 0; k < 3; ++k) {
            terminate_(c[k]);
            freeInstance(c[k]);
        }
    }
    check(mismatches == 0, "100 cycles, three live instances: outputs equal to single-instance runs");
    check(state_bad == 0, "get/set/serialize/deserialize FMU state reproduces the steps");
    return failures != 0;
}

static int bad(void) {
    double v = 0;
    VR badvr = 9999;
    /* wrong token */
    Inst x = inst_new("badtoken", "{not-the-token}");
    check(x == NULL && strstr(last_msg, "token") != NULL, "wrong instantiation token is rejected with a message");
    last_msg[0] = '\0';
    Inst c = inst_new("bad", token);
    check(c != NULL, "instantiate");
    /* wrong call order */
    expect_error(step(c, 0.0, 0.1), "doStep before initialization", "must not be called", "Instantiated");
    /* bad parameters */
    expect_error(set1(c, vr_L1, -1.0), "L1 = -1", "L1", "(0, inf");
    expect_error(set1(c, vr_L1, 0.0), "L1 = 0", "L1", "(0, inf");
    expect_error(set1(c, vr_other, other_bad), "bounded parameter outside its range", "out of range", "valid range");
    expect_error(set1(c, vr_L1, NAN), "L1 = NaN", "L1", "not a finite number");
    /* invalid value references */
    expect_error(set1(c, badvr, 1.0), "set invalid value reference", "invalid value reference 9999", "valid");
    /* illegal sequence: exit before enter */
    expect_error(exitInit(c), "exitInitializationMode before enter", "must not be called", NULL);
    check(init(c) == 0 && exitInit(c) == OKST, "initialize");
    expect_error(get1(c, badvr, &v), "get invalid value reference", "invalid value reference 9999", "valid");
    /* NaN / Inf inputs */
    expect_error(set1(c, vr_in[0], NAN), "input = NaN", VR_IN_NAME, "not a finite number");
    expect_error(set1(c, vr_in[1], INFINITY), "input = Inf", "not a finite number", NULL);
    /* parameter after initialization */
    expect_error(set1(c, vr_L1, 2.0), "set a fixed parameter after initialization", "L1", "before the end of initialization");
    /* setting an output */
    expect_error(set1(c, vr_out, 1.0), "set an output", "cannot be set", NULL);
    /* bad steps */
    expect_error(step(c, 0.0, -0.1), "doStep with h < 0", "communicationStepSize", "> 0");
    expect_error(step(c, 5.0, 0.1), "doStep at a wrong communication point", "currentCommunicationPoint", NULL);
    /* NULL arrays */
#if FMI_VERSION == 3
    expect_error(getReal(c, NULL, 1, NULL, 1), "getReal with NULL arrays", "NULL", NULL);
#else
    expect_error(getReal(c, NULL, 1, NULL), "getReal with NULL arrays", "NULL", NULL);
#endif
    /* still usable after all that */
    check(step(c, 0.0, 0.1) == OKST && get1(c, vr_out, &v) == OKST && isfinite(v), "still steps after the errors");
    terminate_(c);
    expect_error(step(c, 0.1, 0.1), "doStep after terminate", "must not be called", "Terminated");
    freeInstance(c);
#if FMI_VERSION == 3
    fmi3DoStepTYPE *ds = doStepF;
    fmi3Boolean a, b, e;
    fmi3Float64 l;
    check(ds(NULL, 0.0, 0.1, fmi3True, &a, &b, &e, &l) == ERRST, "NULL instance is rejected");
#else
    check(doStepF(NULL, 0.0, 0.1, fmi2True) == ERRST, "NULL instance is rejected");
#endif
    return failures != 0;
}

/* every Real variable readable with status OK is finite (value references 1..499) */
static int reals_finite(Inst c) {
    for (VR vr = 1; vr < 500; ++vr) {
        double v = 0;
        if (get1(c, vr, &v) == OKST && !isfinite(v)) {
            printf("     value reference %u = %g returned with status OK\n", (unsigned)vr, v);
            return 0;
        }
    }
    last_msg[0] = '\0';
    return 1;
}

/* an Integer parameter set before initialization in the overflow cases (env HARNESS_INT_VR, -1: none) */
static long int_vr = -1;
static int int_value = 0;
static int must_refuse = 0; /* the configuration is out of range: initialization must fail */

/* one hostile configuration: L1 (and the inputs) as given; OK implies finite */
static void hostile(const char *what, double L1, double input) {
    char label[256];
    Inst c = inst_new("overflow", token);
    if (!c) { check(0, "instantiate"); return; }
    last_msg[0] = '\0';
    int st = set1(c, vr_L1, L1);
    if (st == OKST && int_vr >= 0) st = seti(c, (VR)int_vr, int_value);
    if (st == OKST) {
        st = init(c) ? ERRST : OKST;
        if (st == OKST) st = exitInit(c);
    }
    if (st != OKST) {
        snprintf(label, sizeof(label), "%s: refused at initialization with a message", what);
        check(st == ERRST && last_msg[0] != '\0', label);
        printf("     log: %s\n", last_msg);
        freeInstance(c);
        return;
    }
    if (must_refuse) {
        snprintf(label, sizeof(label), "%s: out of range, yet initialized", what);
        check(0, label);
        freeInstance(c);
        return;
    }
    snprintf(label, sizeof(label), "%s: initialized, every Real output finite", what);
    check(reals_finite(c), label);
    for (int i = 0; i < 20; ++i) {
        last_msg[0] = '\0';
        int s1 = set1(c, vr_in[0], input);
        int s2 = set1(c, vr_in[1], -input);
        if (s1 != OKST || s2 != OKST) {
            snprintf(label, sizeof(label), "%s: input %g refused with a message", what, input);
            check((s1 == ERRST || s2 == ERRST) && last_msg[0] != '\0', label);
            break;
        }
        st = step(c, i * 0.1, 0.1);
        if (st != OKST) {
            snprintf(label, sizeof(label), "%s: step %d refused with a message", what, i);
            check(st == ERRST && last_msg[0] != '\0', label);
            printf("     log: %s\n", last_msg);
            break;
        }
        if (!reals_finite(c)) {
            snprintf(label, sizeof(label), "%s: step %d returned OK with a non-finite variable", what, i);
            check(0, label);
            break;
        }
    }
    freeInstance(c);
}

static int overflow(void) {
    hostile("L1 = 1e308", 1e308, 0.5);
    hostile("L1 = 1e308, inputs 1e300", 1e308, 1e300);
    hostile("L1 = 3, inputs 1e300", 3.0, 1e300);
    hostile("L1 = 1e-300, inputs 1e300", 1e-300, 1e300);
    const char *iv = getenv("HARNESS_INT_VR");
    if (iv && *iv) {
        int_vr = atol(iv);
        int_value = 1;
        hostile("L1 = 1e308, integer parameter 1", 1e308, 0.5);
        must_refuse = 1; /* copy0_1 beyond +-4e6: q_inf = copy L + q is not resolved */
        int_value = 2147483647;
        hostile("L1 = 3, integer parameter 2147483647", 3.0, 0.5);
        int_value = -2147483647 - 1;
        hostile("L1 = 3, integer parameter -2147483648", 3.0, 0.5);
        must_refuse = 0;
        int_vr = -1;
    }
    check(1, "overflow cases done");
    return failures != 0;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int bench(long n) {
    Inst c = started("bench", 0);
    if (!c) return 1;
    double h = 1e-3, out = 0, t0 = now();
    for (long i = 0; i < n; ++i) {
        double q = 0.5 + 0.4 * sin(1e-3 * i);
        set1(c, vr_in[0], q);
        set1(c, vr_in[1], 0.5 * q);
        if (step(c, i * h, h) != OKST) return 1;
        get1(c, vr_out, &out);
    }
    double dt = now() - t0;
    printf("ns_per_step %.1f (final output %g)\n", 1e9 * dt / n, out);
    freeInstance(c);
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 11) {
        fprintf(stderr, "usage: %s so fmi token vr_in1 vr_in2 vr_out vr_L1 vr_other other_bad mode [n]\n", argv[0]);
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    token = argv[3];
    vr_in[0] = (VR)atol(argv[4]);
    vr_in[1] = (VR)atol(argv[5]);
    vr_out = (VR)atol(argv[6]);
    vr_L1 = (VR)atol(argv[7]);
    vr_other = (VR)atol(argv[8]);
    other_bad = atof(argv[9]);
    load();
    int rc;
    if (!strcmp(argv[10], "cycles")) rc = cycles();
    else if (!strcmp(argv[10], "bad")) rc = bad();
    else if (!strcmp(argv[10], "overflow")) rc = overflow();
    else if (!strcmp(argv[10], "bench")) rc = bench(argc > 11 ? atol(argv[11]) : 100000);
    else { fprintf(stderr, "unknown mode %s\n", argv[10]); rc = 2; }
    dlclose(lib);
    printf("log messages: %d, failures: %d\n", n_msgs, failures);
    return rc;
}
