# Rebuild the committed prebuilt FMI shim (sims/cosim/shim.py uses it when no C compiler exists):
#     make -C sims/cosim/fmi2_shim
# The build pipeline (sims/cosim/shim.py) compiles the same source with the same flags when cc exists.
CC ?= cc
CFLAGS = -O2 -Wall -Wextra -Werror -fPIC -shared

linux64/fmi2_shim.so: fmi2_shim.c
	mkdir -p linux64
	$(CC) $(CFLAGS) -o $@ $< -ldl
	sha256sum $< | cut -d' ' -f1 > linux64/fmi2_shim.c.sha256

.PHONY: clean
clean:
	rm -f linux64/fmi2_shim.so

# The shim's own C check (check/host.c against check/stub_original.c), under valgrind memcheck
# when it is installed: no leak, no invalid access, every expectation of the host holds.
CHECK = /tmp/fmi2_shim_check
.PHONY: check
check: fmi2_shim.c check/host.c check/stub_original.c
	rm -rf $(CHECK) && mkdir -p $(CHECK)/binaries/linux64 $(CHECK)/resources
	$(CC) -O0 -g -Wall -Wextra -Werror -fPIC -shared -o $(CHECK)/binaries/linux64/Vg.so fmi2_shim.c -ldl
	$(CC) -O0 -g -Wall -Wextra -Werror -fPIC -shared -o $(CHECK)/binaries/linux64/Vg_pythonfmu.so check/stub_original.c
	$(CC) -g -Wall -Wextra -Werror -rdynamic -o $(CHECK)/host check/host.c -ldl
	printf 'original=Vg_pythonfmu.so\nerror_code_vr=0\nvar=I 0 local discrete calculated _error_code\nvar=R 1 input continuous none u\nvar=R 2 output continuous calculated y\nvar=R 3 parameter fixed exact p\n' > $(CHECK)/resources/cdpr_fcn_shim.cfg
	$$(command -v valgrind >/dev/null && echo valgrind --leak-check=full --errors-for-leak-kinds=definite,indirect,possible --error-exitcode=7) \
	    $(CHECK)/host $(CHECK)/binaries/linux64/Vg.so file://$(CHECK)/resources
