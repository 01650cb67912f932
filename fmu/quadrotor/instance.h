/*
 * One instance of the quadrotor FMU, knowing no FMI version.
 *
 * The instance holds every variable in one flat array of doubles indexed by value reference
 * (variables.h, generated from modelDescription.xml), runs the state machine (instantiated,
 * initialization, step, terminated), checks the parameters and inputs, steps the model
 * (model.c) and saves, restores and serializes its state.  fmi2Functions.c and
 * fmi3Functions.c are the two API layers over it, as modelica/Reference-FMUs builds each
 * model for both versions: each hands the importer's callbacks over in a QrHost and names its
 * own functions in a QrApi, so that every message speaks of the function the importer called.
 */
#ifndef QUADROTOR_INSTANCE_H
#define QUADROTOR_INSTANCE_H

#include <stddef.h>

/* The status values; fmi2Status and fmi3Status agree with them from OK to Fatal. */
typedef enum { QR_OK = 0, QR_WARNING = 1, QR_DISCARD = 2, QR_ERROR = 3, QR_FATAL = 4 } QrStatus;

#define QR_LOG_EVENTS "logEvents"
#define QR_LOG_WARNING "logStatusWarning"
#define QR_LOG_ERROR "logStatusError"

/* Any function pointer: a layer stores its importer's logger as one and casts it back. */
typedef void (*QrFunction)(void);
typedef void *(*QrAllocate)(size_t count, size_t size);
typedef void (*QrRelease)(void *pointer);

typedef struct QrInstance QrInstance;
typedef struct QrApi QrApi;

/* What the importer handed over at instantiation. */
typedef struct {
    const QrApi *api;
    QrFunction logger;   /* the importer's logger, NULL for none */
    QrAllocate allocate; /* NULL: calloc */
    QrRelease release;   /* NULL: free */
    void *env;           /* passed back to the logger */
    const char *name;    /* the instance name (NULL: none given; messages then say "?") */
    int logging_on;      /* log the category logEvents */
} QrHost;

/* An API layer: how a message reaches the importer's logger, and the names of the layer's
 * functions the messages speak of. */
struct QrApi {
    void (*emit)(const QrHost *host, QrStatus status, const char *category, const char *message);
    const char *set_debug_logging;
    const char *instantiate;
    const char *token;            /* what the instantiation token is called */
    const char *exit_initialization;
    const char *terminate;
    const char *get;
    const char *set;
    const char *do_step;
    const char *get_state;
    const char *set_state;
    const char *serialized_size;
    const char *serialize;
    const char *deserialize;
    int serves_time;              /* time is a variable (value reference VR_TIME) */
};

#if defined(__GNUC__)
#define QR_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define QR_PRINTF(a, b)
#endif

/* Format a message and hand it to the host's logger (logEvents only when logging is on). */
void qr_host_log(const QrHost *host, QrStatus status, const char *category, const char *fmt, ...)
    QR_PRINTF(4, 5);

/* Format an error message and hand it to the instance's logger (category logStatusError). */
void qr_log_error(const QrInstance *c, const char *fmt, ...) QR_PRINTF(2, 3);

/* A new instance at its start values, or NULL (said to the host's logger) when the instance
 * name is missing, the token is not the GUID or memory runs out. */
QrInstance *qr_instantiate(const QrHost *host, const char *token);
void qr_free_instance(QrInstance *c);

QrStatus qr_set_debug_logging(QrInstance *c, int logging_on, size_t n_categories,
                              const char *const categories[]);
/* The start time, before initialization; `function` is the caller's name. */
QrStatus qr_setup_experiment(QrInstance *c, const char *function, double start_time);
QrStatus qr_enter_initialization(QrInstance *c, const char *function);
QrStatus qr_exit_initialization(QrInstance *c);
QrStatus qr_terminate(QrInstance *c);
void qr_reset(QrInstance *c);

QrStatus qr_get(QrInstance *c, const unsigned int vr[], size_t nvr, double value[]);
QrStatus qr_set(QrInstance *c, const unsigned int vr[], size_t nvr, const double value[]);
/* The FMU's time: the start time, then the end of the last step done. */
double qr_time(const QrInstance *c);
/* One communication step from t; the FMU's time afterwards in *time_after (if not NULL). */
QrStatus qr_do_step(QrInstance *c, double t, double dt, double *time_after);

QrStatus qr_get_state(QrInstance *c, void **state);
QrStatus qr_set_state(QrInstance *c, const void *state);
QrStatus qr_free_state(QrInstance *c, void **state);
QrStatus qr_serialized_size(QrInstance *c, size_t *size);
QrStatus qr_serialize(QrInstance *c, const void *state, void *buffer, size_t size);
QrStatus qr_deserialize(QrInstance *c, const void *buffer, size_t size, void **state);

/* An error for a function this FMU does not provide (`why` says which flag says so). */
QrStatus qr_not_supported(QrInstance *c, const char *function, const char *why);
/* A getter or setter of a type this FMU has no variables of: OK for none, else an error. */
QrStatus qr_no_variables(QrInstance *c, const char *function, size_t nvr);

#endif /* QUADROTOR_INSTANCE_H */
