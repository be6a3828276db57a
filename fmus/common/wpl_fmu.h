/* wpl_fmu.h - the instance record shared by fmi2_cs.c and one model file.
 *
 * Every wpl-mbd FMU is fmi2_cs.c (the FMI 2.0 co-simulation API, state machine and
 * argument checks) plus one model file that implements the five model_* functions below.
 * config.h (per model) defines MODEL_IDENTIFIER, MODEL_GUID, N_REAL, N_INTEGER,
 * the causality tables REAL_CAUSALITY / INTEGER_CAUSALITY and the type ModelData.
 */
#ifndef WPL_FMU_H
#define WPL_FMU_H

#include <stddef.h>
#include "fmi2Functions.h"
#include "config.h"

/* internal symbols stay inside the shared library even if a host loads it RTLD_GLOBAL */
#if defined(__GNUC__) && !defined(_WIN32)
#define WPL_INTERNAL __attribute__((visibility("hidden")))
#else
#define WPL_INTERNAL
#endif

/* causality codes used in the REAL_CAUSALITY / INTEGER_CAUSALITY tables of config.h */
#define CAUS_PARAMETER 'p' /* fixed parameter: set before fmi2ExitInitializationMode */
#define CAUS_INPUT 'i'
#define CAUS_OUTPUT 'o'
#define CAUS_LOCAL 'l'

typedef enum {
    MODE_INSTANTIATED = 1,
    MODE_INITIALIZATION = 2,
    MODE_STEP = 4,
    MODE_TERMINATED = 8,
    MODE_ERROR = 16
} Mode;

typedef struct Instance {
    char *name;
    fmi2CallbackFunctions cb;
    int logging_on;
    unsigned log_mask; /* bit k: category k of LOG_CATEGORIES in fmi2_cs.c is enabled */
    Mode mode;
    double start_time;
    double stop_time;
    int stop_time_defined;
    double time;       /* current communication point */
    int dirty;         /* outputs must be recomputed before the next fmi2Get* */
    fmi2Real r[N_REAL];
    fmi2Integer i[N_INTEGER > 0 ? N_INTEGER : 1];
    ModelData m;
} Instance;

/* ---- implemented by the model file ---- */
/* causality code and name of every Real / Integer variable, indexed by value reference */
WPL_INTERNAL extern const char REAL_CAUSALITY[N_REAL];
WPL_INTERNAL extern const char *const REAL_NAMES[N_REAL];
WPL_INTERNAL extern const char INTEGER_CAUSALITY[N_INTEGER > 0 ? N_INTEGER : 1];
WPL_INTERNAL extern const char *const INTEGER_NAMES[N_INTEGER > 0 ? N_INTEGER : 1];
/* start values of every variable and empty model state (fmi2Instantiate, fmi2Reset) */
WPL_INTERNAL void model_defaults(Instance *c);
/* check the parameters and set the state at c->time from parameters and inputs;
 * may be called more than once (every fmi2Get* in initialization mode) */
WPL_INTERNAL fmi2Status model_initialize(Instance *c);
/* outputs and locals at c->time from the state and the current inputs */
WPL_INTERNAL void model_outputs(Instance *c);
/* advance the state from t to t + h with the inputs set at t */
WPL_INTERNAL fmi2Status model_do_step(Instance *c, double t, double h);
/* release memory held in c->m (fmi2FreeInstance) */
WPL_INTERNAL void model_free(Instance *c);

/* ---- provided by fmi2_cs.c ---- */
/* log through the environment's logger; errors are always logged, others when logging is on */
WPL_INTERNAL void wpl_log(Instance *c, fmi2Status status, const char *category, const char *fmt, ...);
WPL_INTERNAL void *wpl_calloc(Instance *c, size_t n, size_t size);
WPL_INTERNAL void wpl_free(Instance *c, void *p);

#endif
