"""The package cross-compiled for a Cortex-M4F: the flashable image of an STM32F407,
sizes, stack per step, double helpers, instructions per step.

:func:`build_firmware` runs the package's ``make firmware`` (``arm-none-eabi-gcc
-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -O2``, newlib's
``nosys.specs``) and reads what it built:

* ``text``/``data``/``bss`` of the controller's objects and of the linked
  ``firmware.elf`` (``arm-none-eabi-size``), and the RAM of one controller (the struct
  and its ring, from the ELF's symbol sizes); the image ``firmware.bin`` (``objcopy -O
  binary``) for an STM32F407, linked with ``stm32f4.ld`` at 0x08000000 with
  ``firmware_main.c``'s vector table, reset handler and SysTick at the control period:
  its size, its initial stack pointer and reset vector read back and checked;
* the stack of one ``wb_controller_step``: the deepest path of the call graph GCC writes
  with ``-fcallgraph-info=su`` (each function's frame from the compiler), the library
  functions it calls (``fmaxf``, …) added from the ELF's disassembly (the bytes their
  ``push``, ``vpush`` and ``sub sp`` reserve, and what they call in turn);
* every double-precision helper and double ``math.h`` function (:data:`DOUBLE_HELPER`:
  anchored names, ``__aeabi_dadd``, ``__adddf3``, ``sqrt``, … but not ``__math_invalidf``
  or ``__aeabi_lmul``) the controller's objects reference or the ELF links.

:func:`instructions_per_step` counts the instructions of ``wb_controller_step`` under
``qemu-arm`` (user mode, one instruction per translation block, ``-d exec``): a
freestanding program steps the controller ``n`` and ``2n`` times; the difference of the
instructions outside the driver, over ``n``. An instruction count, not cycles (the M4
takes 1 cycle for most, 14 for a division ``vdiv.f32``, more for a load after a store…).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from workbench.codegen.compiler import CompilerError, first_error_line
from workbench.codegen.firmware_source import MATH_FUNCTIONS
from workbench.codegen.package_prefix import package_prefix, prefixed

__all__ = ["DOUBLE_HELPER", "DOUBLE_HELPER_ERE", "build_firmware", "cross_compiler",
           "instructions_per_step", "qemu"]

#: A symbol of double-precision arithmetic, as an extended regular expression that both
#: Python's :mod:`re` and ``grep -E`` read (the package's Makefile greps ``nm`` with it):
#: an EABI double helper (``__aeabi_dadd``, ``__aeabi_d2f``, ``__aeabi_cdcmple``,
#: ``__aeabi_f2d``, ``__aeabi_i2d``, …), a libgcc soft-double one (``__adddf3``,
#: ``__extendsfdf2``, ``__truncdfsf2``, ``__fixdfsi``, ``__floatsidf``, …), newlib's
#: double internals (``__ieee754_log``, ``__math_invalid``, ``__kernel_sin``), or a double
#: ``math.h`` function. Anchored names, not substrings: newlib's single-precision
#: ``__math_invalidf`` (behind ``logf``, ``powf``, ``sqrtf``) and the 64-bit *integer*
#: helpers ``__aeabi_lmul``, ``__aeabi_ldivmod``, ``__aeabi_llsl`` are not double.
DOUBLE_HELPER_ERE = (
    "__aeabi_(d[0-9A-Za-z_]+|cd(r)?cmp[a-z]+|[fi]2d|ui2d|l2d|ul2d)"
    "|__(add|sub|mul|div|neg|cmp|eq|ne|lt|le|gt|ge|unord)df[0-9]"
    "|__extendsfdf2|__truncdfsf2|__fix(uns)?df[sdt]i|__float(un)?[sdt]idf"
    "|__fpclassifyd|__isinfd|__isnand"
    "|__ieee754_(" + "|".join(MATH_FUNCTIONS) + "|rem_pio2)"
    "|__kernel_(sin|cos|tan|rem_pio2|standard)|__math_(invalid|divzero|oflow|uflow"
    "|may_uflow|check_oflow|check_uflow|xflow)"
    "|" + "|".join(MATH_FUNCTIONS))

#: :data:`DOUBLE_HELPER_ERE` for :mod:`re`, matching a whole symbol name.
DOUBLE_HELPER = re.compile(f"^({DOUBLE_HELPER_ERE})$")


def cross_compiler() -> str | None:
    """``$ARM_CC`` or ``arm-none-eabi-gcc`` if installed (None otherwise)."""
    name = os.environ.get("ARM_CC", "arm-none-eabi-gcc")
    return shutil.which(name)


def qemu() -> str | None:
    """``qemu-arm`` (Debian's qemu-user) if installed."""
    return shutil.which("qemu-arm")


def _tool(compiler: str, name: str) -> str:
    """``arm-none-eabi-<name>`` beside the compiler."""
    prefix = re.sub(r"gcc(-[\d.]+)?$", "", os.path.basename(compiler))
    return str(Path(compiler).with_name(prefix + name))


def _run(command, **kwargs) -> str:
    done = subprocess.run(command, capture_output=True, text=True, **kwargs)
    if done.returncode != 0:
        raise CompilerError(f"{' '.join(map(str, command[:3]))} … failed: "
                            f"{first_error_line(done.stderr + done.stdout)}\n"
                            f"{done.stdout}{done.stderr}")
    return done.stdout


def _sizes(size_tool: str, files) -> dict[str, dict[str, int]]:
    out = _run([size_tool, *map(str, files)])
    sizes = {}
    for line in out.splitlines()[1:]:
        text, data, bss, _, _, name = line.split(None, 5)
        sizes[Path(name).name] = {"text": int(text), "data": int(data), "bss": int(bss)}
    return sizes


def _symbols(nm_tool: str, path: Path, undefined: bool = False) -> dict[str, int]:
    """Symbol -> size (``nm -S``), or the undefined symbols (size 0)."""
    out = _run([nm_tool, "-u", str(path)] if undefined else [nm_tool, "-S", str(path)])
    symbols = {}
    for line in out.splitlines():
        parts = line.split()
        if undefined and len(parts) == 2:
            symbols[parts[1]] = 0
        elif len(parts) == 4:
            symbols[parts[3]] = int(parts[1], 16)
    return symbols


def _call_graph(directory: Path) -> tuple[dict[str, int], dict[str, set[str]]]:
    """Frames (bytes) and callees of every function in the ``.ci`` files of GCC's
    ``-fcallgraph-info=su``."""
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    for path in directory.glob("*.ci"):
        text = path.read_text()
        for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]*)"', text):
            found = re.search(r"\\n(\d+) bytes \((static|dynamic[^)]*)\)", label)
            if found:
                if not found.group(2).startswith("static"):
                    raise CompilerError(f"{title} has a {found.group(2)} stack frame")
                frames[title] = int(found.group(1))
        for source, target in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: '
                                         r'"([^"]+)"', text):
            calls.setdefault(source, set()).add(target)
    return frames, calls


def _disassembled_frames(objdump_tool: str, elf: Path) -> tuple[dict[str, int],
                                                                 dict[str, set[str]]]:
    """Frames and callees of every function of ``elf`` from its disassembly (the library's
    functions, which have no ``.su``): ``push``/``vpush`` registers and ``sub sp``."""
    out = _run([objdump_tool, "-d", "--no-show-raw-insn", str(elf)])
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    current = None
    for line in out.splitlines():
        head = re.match(r"^[0-9a-f]+ <([^>]+)>:", line)
        if head:
            current = head.group(1)
            frames[current], calls[current] = 0, set()
            continue
        if current is None or "\t" not in line:
            continue
        instruction = line.split("\t", 1)[1].strip()
        push = re.match(r"(v?push)(?:\.w)?\s+\{([^}]*)\}", instruction)
        if push:
            registers = [r.strip() for r in push.group(2).split(",")]
            count = 0
            for r in registers:
                span = re.match(r"([rsd])(\d+)-[rsd](\d+)", r)
                width = 8 if r.startswith("d") else 4
                count += width * ((int(span.group(3)) - int(span.group(2)) + 1) if span else 1)
            frames[current] += count
        sub = re.match(r"sub(?:\.w)?\s+sp,\s*(?:sp,\s*)?#(\d+)", instruction)
        if sub:
            frames[current] += int(sub.group(1))
        call = re.match(r"(?:bl|blx|b\.w|b)\s+[0-9a-f]+ <([^>+]+)>", instruction)
        if call and call.group(1) != current:
            calls[current].add(call.group(1))
    return frames, calls


def _deepest(root: str, frames: dict[str, int], calls: dict[str, set[str]],
             path: tuple[str, ...] = ()) -> tuple[int, tuple[str, ...]]:
    if root in path:
        raise CompilerError(f"recursion in the controller's call graph: {' -> '.join(path)}")
    below = [_deepest(c, frames, calls, (*path, root)) for c in sorted(calls.get(root, ()))
             if c != "memset" or c in frames]
    depth, chain = max(below, default=(0, ()))
    if root not in frames:
        raise CompilerError(f"no stack frame known for {root}")
    return frames[root] + depth, (root, *chain)


def build_firmware(package: Path) -> dict:
    """``make firmware`` in ``package`` and what it built (see the module docstring).

    Returns
    -------
    dict
        ``{"precision", "objects": {name: {text, data, bss}}, "controller": {text, data,
        bss} (the two objects), "elf": {…}, "image": {flash_bytes, initial_stack,
        reset_handler, part} (the flashable image, ``firmware.bin``), "ram_bytes"
        (struct and ring),
        "stack_per_step_bytes", "stack_path", "double_symbols": sorted list}``.

    Raises
    ------
    CompilerError
        No cross compiler (or make), or the build fails.
    """
    compiler = cross_compiler()
    if compiler is None:
        raise CompilerError("arm-none-eabi-gcc not found: install Debian's gcc-arm-none-eabi "
                            "and libnewlib-arm-none-eabi (or set $ARM_CC)")
    if shutil.which("make") is None:
        raise CompilerError("make not found: install make to build the firmware")
    package = Path(package)
    prefix = package_prefix(package)
    precision = re.search(rf'#define {prefix.upper()}_PRECISION "(\w+)"',
                          (package / f"{prefix}_precision.h").read_text()).group(1)
    # the step's symbol: <prefix>_controller_step_<f32|f64>_<configuration id>
    step = re.search(rf"#define {prefix}_controller_step (\w+)",
                     (package / f"{prefix}_controller.h").read_text()).group(1)
    env = {**os.environ, "ARM_CC": compiler, "ARM_SIZE": _tool(compiler, "size"),
           "ARM_NM": _tool(compiler, "nm"), "ARM_OBJCOPY": _tool(compiler, "objcopy")}
    done = subprocess.run(["make", "-s", "-C", str(package), "firmware"], capture_output=True,
                          text=True, env=env)
    firmware = package / "firmware"
    elf = firmware / "firmware.elf"
    objects = [firmware / f"{prefix}_controller.o", firmware / f"{prefix}_control_gen.o"]
    if not elf.is_file():  # (a float build with double helpers fails after linking)
        raise CompilerError(f"make firmware failed: {first_error_line(done.stderr)}\n"
                            f"{done.stdout}{done.stderr}")
    sizes = _sizes(env["ARM_SIZE"], [*objects, elf])
    controller = {k: sum(sizes[o.name][k] for o in objects) for k in ("text", "data", "bss")}
    linked = _symbols(env["ARM_NM"], elf)
    ram = linked["firmware_controller"] + linked["firmware_ring"]
    referenced = set()
    for obj in objects:
        referenced |= set(_symbols(env["ARM_NM"], obj, undefined=True))
    double = sorted(s for s in referenced | set(linked) if DOUBLE_HELPER.match(s))
    frames, calls = _call_graph(firmware)
    library_frames, library_calls = _disassembled_frames(_tool(compiler, "objdump"), elf)
    # Aliases (__aeabi_dadd is __adddf3): the disassembly names one symbol per address.
    addresses: dict[str, list[str]] = {}
    for line in _run([env["ARM_NM"], str(elf)]).splitlines():
        parts = line.split()
        if len(parts) == 3:
            addresses.setdefault(parts[0], []).append(parts[2])
    for names in addresses.values():
        known = [n for n in names if n in library_frames]
        for name in names:
            if known and name not in library_frames:
                library_frames[name] = library_frames[known[0]]
                library_calls[name] = library_calls[known[0]]
    for name, frame in library_frames.items():  # only what GCC did not report itself
        frames.setdefault(name, frame)
        calls.setdefault(name, library_calls[name])
    stack, path = _deepest(step, frames, calls)
    image = _image(package / "firmware" / "firmware.bin")
    return {"precision": precision, "image": image,
            "objects": {o.name: sizes[o.name] for o in objects},
            "controller": controller, "elf": sizes[elf.name], "ram_bytes": ram,
            "stack_per_step_bytes": stack, "stack_path": list(path),
            "double_symbols": double, "make_returncode": done.returncode}


#: Where the STM32F407's flash and RAM start (``stm32f4.ld``).
FLASH_ORIGIN, RAM_ORIGIN, RAM_BYTES = 0x0800_0000, 0x2000_0000, 128 * 1024


def _image(binary: Path) -> dict:
    """What the flashable image holds at 0x08000000, read back from ``firmware.bin``: its
    size and the first two vector-table entries (the initial stack pointer, the top of
    RAM; the reset handler, a Thumb address in flash), checked."""
    if not binary.is_file():
        raise CompilerError(f"make firmware wrote no {binary.name}")
    data = binary.read_bytes()
    stack, reset = int.from_bytes(data[0:4], "little"), int.from_bytes(data[4:8], "little")
    if stack != RAM_ORIGIN + RAM_BYTES or not (reset & 1 and FLASH_ORIGIN < reset
                                                 < FLASH_ORIGIN + len(data)):
        raise CompilerError(f"{binary.name} has no vector table at its start (stack "
                            f"{stack:#x}, reset {reset:#x})")
    return {"flash_bytes": len(data), "initial_stack": stack, "reset_handler": reset,
            "part": "STM32F407 (flash 0x08000000, 1 MB; RAM 0x20000000, 128 kB)"}


_COUNT_SOURCE = r"""
/* Steps the controller STEPS times and exits (Linux EABI exit): for qemu-arm -d exec. */
#include "wb_controller.h"
static wb_ctrl_real count_ring[WB_RING_SIZE];
static wb_controller count_controller;
volatile wb_ctrl_real count_sink;
void count_start(void) __attribute__((noreturn));
static void count_exit(int code) __attribute__((noreturn));
static void count_exit(int code) {
  register int r0 __asm__("r0") = code;
  register int r7 __asm__("r7") = 1;
  __asm__ volatile("svc 0" : : "r"(r0), "r"(r7));
  for (;;) {}
}
/* inputs from a table: no arithmetic (and no double helper) in the driver itself */
static const wb_ctrl_real count_inputs[17] = {0, 1e-3f, 2e-3f, 3e-3f, 4e-3f, 5e-3f, 6e-3f,
    7e-3f, 8e-3f, 9e-3f, 10e-3f, 11e-3f, 12e-3f, 13e-3f, 14e-3f, 15e-3f, 16e-3f};
void count_start(void) {
  wb_ctrl_real x[WB_NX], ref[3] = {0, 0, 0}, u = 0;
  long k;
  int i;
  const wb_controller_limits limits = wb_controller_default_limits();
  if (wb_controller_init(&count_controller, count_ring, WB_RING_SIZE, &limits) != WB_OK) {
    count_exit(1);
  }
  for (k = 0; k < STEPS; ++k) {
    for (i = 0; i < WB_NX; ++i) x[i] = count_inputs[(k * 7 + 3 * i) % 17];
    if (wb_controller_step(&count_controller, x, ref, &u, 0) < 0) count_exit(2);
    count_sink = u;
  }
  count_exit(0);
}
"""


#: Cortex-M4 cycles of an instruction by mnemonic (the Cortex-M4 Technical Reference
#: Manual's timings, no flash wait states): an estimate, see :func:`estimated_cycles`.
_CYCLES = (("vdiv", 14), ("vsqrt", 14), ("vml", 3), ("vfm", 3), ("vfnm", 3), ("vnml", 3),
           ("sdiv", 7), ("udiv", 7), ("ldrd", 3), ("strd", 3), ("ldr", 2), ("vldr", 2),
           ("umull", 1), ("smull", 1))
#: Cycles a taken branch costs beyond its own (the pipeline refill; 1 to 3 on the M4).
BRANCH_PENALTY = 2


def _cycles_of(mnemonic: str, operands: str) -> int:
    """Cycles of one instruction (without a taken branch's refill)."""
    if mnemonic.startswith(("push", "pop", "ldm", "stm", "vpush", "vpop", "vldm", "vstm")):
        registers = 0
        for r in operands.strip("{} ").split(","):
            span = re.match(r"\s*[rsd](\d+)-[rsd](\d+)", r)
            registers += (int(span.group(2)) - int(span.group(1)) + 1) if span else 1
        return 1 + registers
    for prefix, cycles in _CYCLES:
        if mnemonic.startswith(prefix):
            return cycles
    return 1


def _instruction_table(objdump_tool: str, elf: Path) -> dict[int, tuple[str, str, int]]:
    """address -> (mnemonic, operands, size in bytes) of every instruction of ``elf``."""
    out = _run([objdump_tool, "-d", "--no-show-raw-insn", str(elf)])
    table = {}
    for line in out.splitlines():
        found = re.match(r"^\s+([0-9a-f]+):\t(\S+)\s*(.*)$", line)
        if found:
            table[int(found.group(1), 16)] = (found.group(2), found.group(3), 0)
    addresses = sorted(table)
    for here, after in zip(addresses, [*addresses[1:], addresses[-1] + 2], strict=True):
        mnemonic, operands, _ = table[here]
        table[here] = (mnemonic, operands, after - here)
    return table


def estimated_cycles(trace: list[int], table: dict[int, tuple[str, str, int]]) -> float:
    """Cycles of the executed instructions ``trace`` (their addresses, in order): each by
    :data:`_CYCLES` (1 for the others), plus :data:`BRANCH_PENALTY` where the next
    instruction is not the one after it (a taken branch, a call, a return). An estimate:
    no wait states, no bus contention, the M4's pipelining of consecutive loads not
    credited.

    Examples
    --------
    >>> table = {0: ("adds", "r0, #1", 2), 2: ("vdiv.f32", "s0, s1, s2", 4),
    ...          6: ("b.n", "10", 2), 10: ("pop", "{r4, r5, pc}", 2)}
    >>> estimated_cycles([0, 2, 6, 10], table)  # 1 + 14 + (1 + 2 taken) + (1 + 3)
    22.0
    """
    total = 0
    for here, after in zip(trace, [*trace[1:], None], strict=True):
        mnemonic, operands, size = table.get(here, ("?", "", 2))
        total += _cycles_of(mnemonic, operands)
        if after is not None and after != here + size:
            total += BRANCH_PENALTY
    return float(total)


def instructions_per_step(package: Path, steps: int = 200) -> dict[str, float]:
    """Instructions per ``wb_controller_step`` under ``qemu-arm`` (see the module
    docstring): ``{"total", "cycles", <function>: …}`` per step, the functions of the
    controller and the library it calls, and the cycles :func:`estimated_cycles` estimates
    for them. Raises :class:`CompilerError` without the cross compiler or
    qemu-arm."""
    compiler, emulator = cross_compiler(), qemu()
    if compiler is None or emulator is None:
        raise CompilerError("instruction counts need arm-none-eabi-gcc and qemu-arm "
                            "(Debian's gcc-arm-none-eabi, libnewlib-arm-none-eabi, qemu-user)")
    package = Path(package)
    prefix = package_prefix(package)
    counts = []
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / "count.c"
        source.write_text(prefixed(_COUNT_SOURCE, prefix))
        for n in (steps, 2 * steps):
            elf, log = Path(tmp) / f"count{n}.elf", Path(tmp) / f"count{n}.log"
            _run([compiler, "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                  "-mfloat-abi=hard", "-O2", "-std=c99", f"-DSTEPS={n}", "-I", str(package),
                  "-nostartfiles", "-static", "-e", "count_start", "-o", str(elf),
                  str(source), str(package / f"{prefix}_controller.c"),
                  str(package / f"{prefix}_control_gen.c"), "-lm"])
            # one instruction per translation block: -singlestep (qemu 7), renamed later
            try:
                _run([emulator, "-singlestep", "-d", "exec,nochain", "-D", str(log),
                      str(elf)])
            except CompilerError:
                _run([emulator, "-one-insn-per-tb", "-d", "exec,nochain", "-D", str(log),
                      str(elf)])
            per_function: dict[str, int] = {}
            trace: list[int] = []
            with open(log) as handle:
                for line in handle:
                    if line.startswith("Trace"):
                        name = line.rsplit(None, 1)[-1]
                        if name != "count_start":  # the controller, not the driver
                            trace.append(int(line.split("[", 1)[1].split("/")[1], 16))
                        per_function[name] = per_function.get(name, 0) + 1
            per_function["cycles"] = estimated_cycles(
                trace, _instruction_table(_tool(compiler, "objdump"), elf))
            counts.append(per_function)
    cycles = (counts[1].pop("cycles") - counts[0].pop("cycles")) / steps
    names = set(counts[0]) | set(counts[1])
    result = {n: (counts[1].get(n, 0) - counts[0].get(n, 0)) / steps for n in names
              if n != "count_start"}
    result = {n: v for n, v in sorted(result.items(), key=lambda kv: -kv[1]) if v}
    return {"total": sum(result.values()), "cycles": cycles, **result}
