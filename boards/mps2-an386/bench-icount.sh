#!/usr/bin/env bash
# Instructions per processed sample of the emulated board: QEMU's deterministic
# instruction counting (-icount shift=0) makes one instruction last 1 ns of
# device time, and the board prints its per-sample device time when the
# script ends. A figure, not a pass/fail. Also prints the image size.
set -euo pipefail
cd "$(dirname "$0")"
cargo build --release --locked
ELF=target/thumbv7em-none-eabihf/release/laxity-board-mps2-an386
arm-none-eabi-size "$ELF"
timeout 600 qemu-system-arm -M mps2-an386 -nographic -monitor none \
  -semihosting-config enable=on,target=native -icount shift=0 \
  -serial null -kernel "$ELF"
