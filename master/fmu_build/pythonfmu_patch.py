"""Build-time fix for pythonfmu 0.7.0's binary: neutralise its double destruction of its global PyState at process exit.

libpythonfmu-export.so (copied into every FMU as binaries/linux64/<id>.so) holds a global
std::shared_ptr<PyState> `pyState` and ALSO an __attribute__((destructor)) function
`finalizePythonInterpreter` that resets it.  When the library is still loaded at exit (fmpy never
unloads it), the C++ static destructor of `pyState` runs first (atexit, frees the control block),
then _dl_fini calls finalizePythonInterpreter, which decrements the use count inside the freed
block (valgrind: "Invalid read of size 4 at finalizePythonInterpreter ... inside a block of size 128
free'd").  Depending on the heap layout this corrupts malloc's lists: "corrupted double-linked list",
SIGABRT, exit code 134, after the results were written.  Making finalizePythonInterpreter a plain
`ret` leaves the static destructor as the one owner (the PyState is still destroyed exactly once,
Py_Finalize still runs for non-Python hosts that had it initialise the interpreter).
"""
import struct
import zipfile
from pathlib import Path

SYMBOL = b"finalizePythonInterpreter"
ENDBR64 = bytes.fromhex("f30f1efa")
RET = b"\xc3"


def _symbol_file_offset(elf: bytes, name: bytes) -> int:
    if elf[:4] != b"\x7fELF" or elf[4] != 2 or elf[5] != 1:
        raise ValueError("not a little-endian ELF64 file")
    e_phoff, e_shoff = struct.unpack_from("<QQ", elf, 0x20)
    e_phentsize, e_phnum, e_shentsize, e_shnum = struct.unpack_from("<HHHH", elf, 0x36)
    sections = [struct.unpack_from("<IIQQQQIIQQ", elf, e_shoff + i * e_shentsize) for i in range(e_shnum)]
    for sh in sections:
        if sh[1] != 11:  # SHT_DYNSYM
            continue
        strtab = sections[sh[6]]  # sh_link
        str_off = strtab[4]
        for k in range(sh[5] // sh[9]):  # sh_size / sh_entsize
            st_name, st_info, st_other, st_shndx, st_value, st_size = struct.unpack_from(
                "<IBBHQQ", elf, sh[4] + k * sh[9])
            end = elf.index(b"\0", str_off + st_name)
            if elf[str_off + st_name:end] == name and st_value:
                for i in range(e_phnum):  # vaddr -> file offset through the PT_LOAD segments
                    p_type, _, p_offset, p_vaddr, _, p_filesz, _, _ = struct.unpack_from(
                        "<IIQQQQQQ", elf, e_phoff + i * e_phentsize)
                    if p_type == 1 and p_vaddr <= st_value < p_vaddr + p_filesz:
                        return st_value - p_vaddr + p_offset
    raise ValueError(f"symbol {name.decode()} not found")


def patch_so_bytes(elf: bytes) -> bytes:
    """Return the library with finalizePythonInterpreter turned into `ret` (idempotent)."""
    off = _symbol_file_offset(elf, SYMBOL)
    head = elf[off:off + 4]
    if head[:1] == RET:
        return elf  # already patched
    if head != ENDBR64 and head[:1] not in (b"\x55", b"\x48", b"\x41", b"\x53"):  # endbr64 / usual prologues
        raise ValueError(f"unexpected code at {SYMBOL.decode()}: {head.hex()} (pythonfmu version changed?)")
    out = bytearray(elf)
    out[off] = RET[0]
    return bytes(out)


def patch_members(name: str, data: bytes) -> bytes:
    """Patch one FMU member if it is a Linux pythonfmu library (used by vrtcosim.fmu_build.build)."""
    if name.startswith("binaries/linux64/") and name.endswith(".so"):
        return patch_so_bytes(data)
    return data


def patch_fmu(fmu: Path) -> bool:
    """Patch binaries/linux64/*.so inside an FMU in place; True if something changed."""
    fmu = Path(fmu)
    tmp = fmu.with_suffix(".patching")
    changed = False
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.startswith("binaries/linux64/") and item.filename.endswith(".so"):
                new = patch_so_bytes(data)
                changed |= new != data
                data = new
            zout.writestr(item, data)
    tmp.replace(fmu)
    return changed


if __name__ == "__main__":
    import sys
    for f in sys.argv[1:]:
        print(f, "patched" if patch_fmu(Path(f)) else "unchanged")
