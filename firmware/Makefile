# occjax LED test rig firmware.
#   make            AVR image (build/avr/rig.elf, .hex), host tier (unit tests, fuzzer, rig_host)
#                   and the simavr harness (build/sim/rig_sim) where the toolchains are installed
#   make test       host tier (ASan/UBSan unit tests + bounded fuzz) and firmware tier (pytest
#                   tests/test_firmware*.py run the AVR image under the simavr harness)
#   make host       host tier only;  make avr / make sim: the AVR image / the harness
# Variables: BUILD (default build), FUZZ_ITERS, PYTHON.
BUILD ?= build
PYTHON ?= python3
FUZZ_ITERS ?= 1000000
CC ?= gcc
AVR_CC ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE ?= avr-size
MCU = atmega328p
F_CPU = 16000000UL
VECTORS = ../tests/vectors/line_code.json

CORE_SRC = core/rig_config.c core/rig_packet.c core/rig_sched.c core/rig_cmd.c
CORE_HDR = $(wildcard core/*.h)
WARN = -Wall -Wextra -Wshadow -Wconversion -Wno-sign-conversion
HOST_CFLAGS = -std=c11 -O1 -g $(WARN) -fsanitize=address,undefined -fno-omit-frame-pointer \
              -fno-sanitize-recover=all -Icore -I$(BUILD)/host -Itests
AVR_CFLAGS = -std=gnu11 -mmcu=$(MCU) -DF_CPU=$(F_CPU) -O2 $(WARN) -Wno-conversion -ffunction-sections \
             -fdata-sections -Icore
SIM_CFLAGS = -std=gnu11 -O2 -Wall -Wextra $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
SIM_LIBS = $(shell pkg-config --libs simavr 2>/dev/null || echo -lsimavr) -lelf -lpthread

HAVE_AVR := $(shell command -v $(AVR_CC) >/dev/null 2>&1 && echo 1)
HAVE_SIMAVR := $(shell test -f /usr/include/simavr/sim_avr.h && echo 1)

DEFAULT = host
ifeq ($(HAVE_AVR),1)
DEFAULT += avr
endif
ifeq ($(HAVE_SIMAVR),1)
DEFAULT += sim
endif

.PHONY: all host avr sim test test-host test-firmware clean
all: $(DEFAULT)

host: $(BUILD)/host/test_core $(BUILD)/host/fuzz_cmd $(BUILD)/host/rig_host
avr: $(BUILD)/avr/rig.elf $(BUILD)/avr/rig.hex
sim: $(BUILD)/sim/rig_sim

$(BUILD)/host/vectors.h: $(VECTORS) tools/gen_vectors.py
	@mkdir -p $(@D)
	$(PYTHON) tools/gen_vectors.py $(VECTORS) $@

$(BUILD)/host/test_core: tests/test_core.c tests/host_hal.h $(CORE_SRC) $(CORE_HDR) $(BUILD)/host/vectors.h
	$(CC) $(HOST_CFLAGS) -o $@ tests/test_core.c $(CORE_SRC) -lm

$(BUILD)/host/fuzz_cmd: tests/fuzz_cmd.c tests/host_hal.h $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(@D)
	$(CC) $(HOST_CFLAGS) -o $@ tests/fuzz_cmd.c $(CORE_SRC)

$(BUILD)/host/rig_host: host/rig_host.c $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(@D)
	$(CC) -std=gnu11 -O2 -g $(WARN) -Icore -o $@ host/rig_host.c $(CORE_SRC)

$(BUILD)/avr/rig.elf: avr/main.c $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -Wl,--gc-sections -o $@ avr/main.c $(filter-out core/rig_sched.c,$(CORE_SRC))
	$(AVR_SIZE) $@

$(BUILD)/avr/rig.hex: $(BUILD)/avr/rig.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD)/sim/rig_sim: sim/rig_sim.c
	@mkdir -p $(@D)
	$(CC) $(SIM_CFLAGS) -o $@ sim/rig_sim.c $(SIM_LIBS)

test: test-host test-firmware

test-host: host
	$(BUILD)/host/test_core
	$(BUILD)/host/fuzz_cmd $(FUZZ_ITERS)

test-firmware: avr sim
	cd .. && $(PYTHON) -m pytest -q -p no:cacheprovider tests/test_firmware.py tests/test_rig.py tests/test_rig_capture.py

clean:
	rm -rf $(BUILD)
