/* a stand-in for pythonfmu's binary: every fmi2* function, in C, for valgrind of the shim */
#include <stdlib.h>
#include <string.h>
typedef void *C; typedef unsigned int VR; typedef int S;
typedef struct { void (*logger)(void *, const char *, S, const char *, const char *, ...);
  void *a, *f, *sf; void *env; } CB;
typedef struct { const CB *cb; int code; double y; } Inst;
C fmi2Instantiate(const char *n, int t, const char *g, const char *r, const CB *cb, int v, int l) {
  (void)n;(void)t;(void)g;(void)r;(void)v;(void)l; Inst *i = calloc(1, sizeof *i); i->cb = cb; return i; }
void fmi2FreeInstance(C c) { free(c); }
S fmi2SetDebugLogging(C c, int a, size_t b, const char *const d[]) { (void)c;(void)a;(void)b;(void)d; return 0; }
S fmi2SetupExperiment(C c, int a, double b, double d, int e, double f) { (void)c;(void)a;(void)b;(void)d;(void)e;(void)f; return 0; }
S fmi2EnterInitializationMode(C c) { (void)c; return 0; }
S fmi2ExitInitializationMode(C c) { Inst *i = c; if (i->y < 0) { i->code = 1;
  i->cb->logger(i->cb->env, "x", 3, "logStatusError", "exit failed: y < 0 (100% sure, a '%s' in the text)\ntraceback"); } return 0; }
S fmi2Terminate(C c) { (void)c; return 0; }
S fmi2Reset(C c) { Inst *i = c; i->code = 0; i->y = 0; return 0; }
S fmi2GetReal(C c, const VR v[], size_t n, double x[]) { for (size_t k = 0; k < n; ++k) x[k] = ((Inst *)c)->y + v[k]; return 0; }
S fmi2GetInteger(C c, const VR v[], size_t n, int x[]) { (void)v; for (size_t k = 0; k < n; ++k) x[k] = ((Inst *)c)->code; return 0; }
S fmi2GetBoolean(C c, const VR v[], size_t n, int x[]) { (void)c;(void)v; for (size_t k = 0; k < n; ++k) x[k] = 0; return 0; }
S fmi2GetString(C c, const VR v[], size_t n, const char *x[]) { (void)c;(void)v; for (size_t k = 0; k < n; ++k) x[k] = ""; return 0; }
S fmi2SetReal(C c, const VR v[], size_t n, const double x[]) { (void)v; if (n) ((Inst *)c)->y = x[0]; return 0; }
S fmi2SetInteger(C c, const VR v[], size_t n, const int x[]) { (void)c;(void)v;(void)n;(void)x; return 0; }
S fmi2SetBoolean(C c, const VR v[], size_t n, const int x[]) { (void)c;(void)v;(void)n;(void)x; return 0; }
S fmi2SetString(C c, const VR v[], size_t n, const char *const x[]) { (void)c;(void)v;(void)n;(void)x; return 0; }
S fmi2GetFMUstate(C c, void **s) { if (!*s) *s = malloc(sizeof(double)); *(double *)*s = ((Inst *)c)->y; return 0; }
S fmi2SetFMUstate(C c, void *s) { ((Inst *)c)->y = *(double *)s; ((Inst *)c)->code = 0; return 0; }
S fmi2FreeFMUstate(C c, void **s) { (void)c; free(*s); *s = NULL; return 0; }
S fmi2SerializedFMUstateSize(C c, void *s, size_t *n) { (void)c;(void)s; *n = sizeof(double); return 0; }
S fmi2SerializeFMUstate(C c, void *s, char b[], size_t n) { (void)c; memcpy(b, s, n); return 0; }
S fmi2DeSerializeFMUstate(C c, const char b[], size_t n, void **s) { (void)c; *s = malloc(sizeof(double)); memcpy(*s, b, n); return 0; }
S fmi2GetDirectionalDerivative(C c, const VR a[], size_t b, const VR d[], size_t e, const double f[], double g[]) { (void)c;(void)a;(void)b;(void)d;(void)e;(void)f;(void)g; return 2; }
S fmi2SetRealInputDerivatives(C c, const VR a[], size_t b, const int d[], const double e[]) { (void)c;(void)a;(void)b;(void)d;(void)e; return 2; }
S fmi2GetRealOutputDerivatives(C c, const VR a[], size_t b, const int d[], double e[]) { (void)c;(void)a;(void)b;(void)d;(void)e; return 2; }
S fmi2DoStep(C c, double a, double b, int d) { (void)a;(void)b;(void)d; return ((Inst *)c)->code ? 2 : 0; }
S fmi2CancelStep(C c) { (void)c; return 0; }
S fmi2GetStatus(C c, int k, S *v) { (void)c;(void)k; *v = 0; return 0; }
S fmi2GetRealStatus(C c, int k, double *v) { (void)c;(void)k; *v = 0; return 0; }
S fmi2GetIntegerStatus(C c, int k, int *v) { (void)c;(void)k; *v = 0; return 0; }
S fmi2GetBooleanStatus(C c, int k, int *v) { (void)c;(void)k; *v = 0; return 0; }
S fmi2GetStringStatus(C c, int k, const char **v) { (void)c;(void)k; *v = ""; return 0; }
int Py_IsInitialized(void) { return 1; }
