# workbench-rig: the reference rig side in C99 (POSIX sockets, libc + libm).
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Wpedantic
LDLIBS = -lm
OBJ = rig_server.o json.o plant.o

workbench-rig: $(OBJ)
	$(CC) $(CFLAGS) -o $@ $(OBJ) $(LDLIBS)

rig_server.o: rig_server.c json.h plant.h
json.o: json.c json.h
plant.o: plant.c plant.h

clean:
	rm -f workbench-rig $(OBJ)

.PHONY: clean
