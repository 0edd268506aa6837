/* A C host walking the shim through its state machine and FMU states (run: make -C sims/cosim/fmi2_shim check,
 * under valgrind memcheck when installed). The original is check/stub_original.c, a C stand-in for
 * pythonfmu's binary, so that valgrind sees only the shim. Exit 0: every expectation held. */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
typedef void *C; typedef unsigned int VR; typedef int S;
typedef struct { void (*logger)(void *, const char *, S, const char *, const char *, ...);
  void *(*a)(size_t, size_t); void (*f)(void *); void *sf; void *env; } CB;
static int n_logged;
static void logger(void *env, const char *n, S s, const char *cat, const char *fmt, ...) {
  char buf[2048]; va_list ap; va_start(ap, fmt); vsnprintf(buf, sizeof buf, fmt, ap); va_end(ap);
  (void)env; ++n_logged; printf("  log [%s] %d %s: %s\n", n, s, cat, buf); }
#define F(name, ret, ...) ret (*name)(__VA_ARGS__); *(void **)&name = dlsym(h, #name)
#define EXPECT(cond) do { if (!(cond)) { printf("FAILED line %d: %s\n", __LINE__, #cond); return 1; } } while (0)
int main(int argc, char **argv) {
  void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL); if (!h) { puts(dlerror()); return 1; }
  (void)argc;
  F(fmi2Instantiate, C, const char *, int, const char *, const char *, const CB *, int, int);
  F(fmi2FreeInstance, void, C); F(fmi2SetupExperiment, S, C, int, double, double, int, double);
  F(fmi2EnterInitializationMode, S, C); F(fmi2ExitInitializationMode, S, C);
  F(fmi2DoStep, S, C, double, double, int); F(fmi2Reset, S, C); F(fmi2Terminate, S, C);
  F(fmi2SetReal, S, C, const VR *, size_t, const double *); F(fmi2GetReal, S, C, const VR *, size_t, double *);
  F(fmi2GetFMUstate, S, C, void **); F(fmi2SetFMUstate, S, C, void *); F(fmi2FreeFMUstate, S, C, void **);
  F(fmi2SerializedFMUstateSize, S, C, void *, size_t *); F(fmi2SerializeFMUstate, S, C, void *, char *, size_t);
  F(fmi2DeSerializeFMUstate, S, C, const char *, size_t, void **);
  CB cb = {logger, calloc, free, NULL, NULL};
  VR in = 1, out = 2, par = 3; double x = 1.0, y; void *st = NULL, *st2 = NULL, *leak = NULL; size_t n;
  for (int round = 0; round < 3; ++round) {
    C c = fmi2Instantiate("vg", 1, "g", argv[2], &cb, 0, round == 1 ? 0 : 1); EXPECT(c);
    EXPECT(fmi2DoStep(c, 0, 0.1, 1) == 3);                  /* before initialization */
    EXPECT(fmi2DoStep(c, 0, 0.1, 1) == 3);                  /* error state */
    EXPECT(fmi2Reset(c) == 0);
    EXPECT(fmi2SetReal(c, &out, 1, &x) == 3);              /* an output */
    EXPECT(fmi2Reset(c) == 0);
    EXPECT(fmi2SetupExperiment(c, 0, 0, 0, 0, 0) == 0);
    EXPECT(fmi2SetReal(c, &par, 1, &x) == 0);
    EXPECT(fmi2EnterInitializationMode(c) == 0);
    EXPECT(fmi2GetReal(c, &out, 1, &y) == 0);
    EXPECT(fmi2ExitInitializationMode(c) == 0);
    EXPECT(fmi2SetReal(c, &par, 1, &x) == 3);              /* fixed parameter after init */
    EXPECT(fmi2Reset(c) == 0);
    EXPECT(fmi2EnterInitializationMode(c) == 0 && fmi2ExitInitializationMode(c) == 0);
    EXPECT(fmi2GetFMUstate(c, &st) == 0 && fmi2GetFMUstate(c, &st) == 0);
    EXPECT(fmi2GetFMUstate(c, &leak) == 0);                /* freed with the instance */
    EXPECT(fmi2SerializedFMUstateSize(c, st, &n) == 0);
    char *blob = malloc(n); EXPECT(fmi2SerializeFMUstate(c, st, blob, n) == 0);
    EXPECT(fmi2DeSerializeFMUstate(c, blob, n, &st2) == 0); free(blob);
    x = -1.0; EXPECT(fmi2SetReal(c, &in, 1, &x) == 0);
    EXPECT(fmi2DoStep(c, 0, 0.1, 1) == 0);
    EXPECT(fmi2SetFMUstate(c, st2) == 0 && fmi2FreeFMUstate(c, &st2) == 0 && fmi2FreeFMUstate(c, &st) == 0);
    EXPECT(fmi2Reset(c) == 0);
    EXPECT(fmi2SetReal(c, &in, 1, &x) == 0 && fmi2EnterInitializationMode(c) == 0);
    EXPECT(fmi2ExitInitializationMode(c) == 3);            /* the slave's error */
    EXPECT(fmi2DoStep(c, 0, 0.1, 1) == 3 && fmi2GetReal(c, &out, 1, &y) == 0 && fmi2Terminate(c) == 0);
    x = 1.0; leak = NULL;
    fmi2FreeInstance(c);
  }
  printf("ok, %d messages\n", n_logged);
  return 0;
}
int Py_IsInitialized(void) { return 1; }
