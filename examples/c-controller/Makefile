# The system compiler, nothing else: `make` builds the SocketCAN controller and the library the host tests load.
CC ?= cc
CFLAGS ?= -std=c11 -D_DEFAULT_SOURCE -O2 -Wall -Wextra -Werror
OUT ?= .

all: $(OUT)/pmsm-c-controller $(OUT)/libpmsm_ctrl.so

$(OUT)/pmsm-c-controller: main.c pmsm_ctrl.c pmsm_ctrl.h
	$(CC) $(CFLAGS) -o $@ main.c pmsm_ctrl.c -lm

$(OUT)/libpmsm_ctrl.so: pmsm_ctrl.c pmsm_ctrl.h
	$(CC) $(CFLAGS) -fPIC -shared -o $@ pmsm_ctrl.c -lm

clean:
	rm -f $(OUT)/pmsm-c-controller $(OUT)/libpmsm_ctrl.so

.PHONY: all clean
