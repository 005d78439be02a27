"""Build-time fix for pythonfmu 0.7.0's binary: neutralise its double destruction of its global PyState at process exit.

More: docs/internals.md, section ``vrtcosim.fmu_build.pythonfmu_patch``.
"""
import re
import struct
import sys
import sysconfig
import zipfile
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from vrtcosim.errors import VrtcosimError
from vrtcosim.files import check_output, replace_at_end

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


def patch_members(name: str, data: bytes, libpython: Optional[str] = None) -> bytes:
    """Patch one FMU member if it is a Linux pythonfmu library (used by vrtcosim.fmu_build.build).

    ``libpython``: also record that name as the binary's DT_AUXILIARY (None: leave DT_SONAME).
    """
    if name.startswith("binaries/linux64/") and name.endswith(".so"):
        fixed = patch_so_bytes(data)
        if libpython is None:
            return fixed
        out = add_auxiliary(fixed, libpython)
        problems = verify_auxiliary(fixed, out, libpython)
        if problems:
            raise ValueError(f"{name}: the DT_AUXILIARY edit did not verify: " + "; ".join(problems))
        return out
    return data


def patch_fmu(fmu: Path) -> bool:
    """Patch binaries/linux64/*.so inside an FMU in place; True if something changed."""
    fmu = check_output(Path(fmu), what="FMU")  # before it is read: never a link, never a FIFO
    changed = False
    # replaced whole through the safe writer: never through a link, no predictable temporary name
    with zipfile.ZipFile(fmu) as zin, replace_at_end(fmu, "wb", what="FMU") as f, \
            zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.startswith("binaries/linux64/") and item.filename.endswith(".so"):
                new = patch_so_bytes(data)
                changed |= new != data
                data = new
            zout.writestr(item, data)
    return changed


# ---------------------------------------------------------------------- DT_AUXILIARY = libpython
DT_NULL, DT_NEEDED, DT_STRTAB, DT_STRSZ, DT_SONAME, DT_RPATH, DT_RUNPATH = 0, 1, 5, 10, 14, 15, 29
DT_AUXILIARY, DT_FILTER = 0x7FFFFFFD, 0x7FFFFFFF
DT_VERNEED, DT_VERNEEDNUM, DT_VERDEF, DT_VERDEFNUM = 0x6FFFFFFE, 0x6FFFFFFF, 0x6FFFFFFC, 0x6FFFFFFD
_STRING_TAGS = (DT_NEEDED, DT_SONAME, DT_RPATH, DT_RUNPATH, DT_AUXILIARY, DT_FILTER)
# what the build accepts for the recorded name: a CPython 3 shared library of one minor version
LIBPYTHON_RE = re.compile(r"libpython3\.[0-9]{1,2}[dt]?\.so(\.1\.0)?")


def default_libpython() -> str:
    """The shared libpython of the building interpreter's minor version, by its usual soname."""
    return f"libpython3.{sys.version_info.minor}{getattr(sys, 'abiflags', '')}.so.1.0"


def check_libpython_name(name: str) -> str:
    """Return ``name`` if it is a libpython soname the build may record, else raise ValueError."""
    if not isinstance(name, str) or not LIBPYTHON_RE.fullmatch(name):
        raise ValueError(f"--libpython {name!r} is not a CPython 3 shared library name "
                         f"(expected e.g. {default_libpython()!r}: libpython3.N[d|t].so[.1.0])")
    return name


class _Elf:
    """The few ELF64 tables the edit touches: PT_LOAD/PT_DYNAMIC, dynamic entries, .dynstr, .dynsym."""

    def __init__(self, elf: bytes):
        if elf[:4] != b"\x7fELF" or elf[4] != 2 or elf[5] != 1:
            raise ValueError("not a little-endian ELF64 file")
        self.b = elf
        e_phoff, e_shoff = struct.unpack_from("<QQ", elf, 0x20)
        e_phentsize, e_phnum, e_shentsize, e_shnum = struct.unpack_from("<HHHH", elf, 0x36)
        self.phdrs = [struct.unpack_from("<IIQQQQQQ", elf, e_phoff + i * e_phentsize) for i in range(e_phnum)]
        self.sections = [struct.unpack_from("<IIQQQQIIQQ", elf, e_shoff + i * e_shentsize) for i in range(e_shnum)]
        dyn = [p for p in self.phdrs if p[0] == 2]  # PT_DYNAMIC
        if len(dyn) != 1:
            raise ValueError("no (or several) PT_DYNAMIC segments")
        self.dyn = []  # (file offset of the entry, tag, value)
        off = dyn[0][2]
        while off + 16 <= dyn[0][2] + dyn[0][5]:
            tag, val = struct.unpack_from("<qQ", elf, off)
            self.dyn.append((off, tag, val))
            if tag == DT_NULL:
                break
            off += 16
        tags = {t: v for _, t, v in self.dyn}
        self.strtab = self.file_offset(tags[DT_STRTAB])
        self.strsz = tags[DT_STRSZ]
        self.tags = tags

    def file_offset(self, vaddr: int) -> int:
        for p_type, _, p_offset, p_vaddr, _, p_filesz, _, _ in self.phdrs:
            if p_type == 1 and p_vaddr <= vaddr < p_vaddr + p_filesz:
                return vaddr - p_vaddr + p_offset
        raise ValueError(f"address {vaddr:#x} is in no PT_LOAD segment")

    def string(self, off: int) -> str:
        start = self.strtab + off
        return self.b[start:self.b.index(b"\0", start)].decode("utf-8", "replace")

    def dynsym(self) -> List[Tuple[int, int, int]]:
        """(st_name, st_info, st_shndx) of every dynamic symbol."""
        out = []
        for sh in self.sections:
            if sh[1] == 11:  # SHT_DYNSYM
                for k in range(sh[5] // sh[9]):
                    st_name, st_info, _, st_shndx = struct.unpack_from("<IBBH", self.b, sh[4] + k * sh[9])
                    out.append((st_name, st_info, st_shndx))
        return out

    def exported(self) -> List[str]:
        """Names of the global/weak symbols this object defines."""
        return [self.string(n) for n, info, shndx in self.dynsym() if shndx != 0 and (info >> 4) in (1, 2) and n]

    def version_needs(self) -> Dict[str, List[str]]:
        """{needed file: [version names]} from DT_VERNEED (e.g. libc.so.6: GLIBC_2.2.5, ...)."""
        out: Dict[str, List[str]] = {}
        if DT_VERNEED not in self.tags:
            return out
        off = self.file_offset(self.tags[DT_VERNEED])
        for _ in range(self.tags.get(DT_VERNEEDNUM, 0)):
            _, vn_cnt, vn_file, vn_aux, vn_next = struct.unpack_from("<HHIII", self.b, off)
            names = out.setdefault(self.string(vn_file), [])
            a = off + vn_aux
            for _ in range(vn_cnt):
                _, _, _, vna_name, vna_next = struct.unpack_from("<IHHII", self.b, a)
                names.append(self.string(vna_name))
                a += vna_next
            off += vn_next
        return out

    def string_refs(self) -> List[Tuple[str, int]]:
        """Every reference into .dynstr: (who, offset)."""
        refs = [(f"dynamic tag {t:#x}", v) for _, t, v in self.dyn if t in _STRING_TAGS]
        refs += [("symbol", n) for n, _, _ in self.dynsym() if n]
        for tag, num, kind in ((DT_VERNEED, DT_VERNEEDNUM, "verneed"), (DT_VERDEF, DT_VERDEFNUM, "verdef")):
            if tag not in self.tags:
                continue
            off = self.file_offset(self.tags[tag])
            for _ in range(self.tags.get(num, 0)):
                if kind == "verneed":
                    _, cnt, vn_file, aux, nxt = struct.unpack_from("<HHIII", self.b, off)
                    refs.append(("verneed file", vn_file))
                    a = off + aux
                    for _ in range(cnt):
                        _, _, _, name, anext = struct.unpack_from("<IHHII", self.b, a)
                        refs.append(("verneed version", name))
                        a += anext
                else:
                    _, _, _, cnt, _, aux, nxt = struct.unpack_from("<HHHHIII", self.b, off)
                    a = off + aux
                    for _ in range(cnt):
                        name, anext = struct.unpack_from("<II", self.b, a)
                        refs.append(("verdef", name))
                        a += anext
                off += nxt
        return refs


def auxiliary_of(elf: bytes) -> Optional[str]:
    """The DT_AUXILIARY name of a library (None if it has none)."""
    e = _Elf(elf)
    names = [e.string(v) for _, t, v in e.dyn if t == DT_AUXILIARY]
    return names[0] if names else None


def add_auxiliary(elf: bytes, name: str) -> bytes:
    """Retag the DT_SONAME entry as DT_AUXILIARY ``name``, writing the name over the soname string.

    Idempotent for the same name.  Refused if the name is longer than the old soname or if
    anything else in the binary references the soname's bytes in .dynstr.
    """
    check_libpython_name(name)
    e = _Elf(elf)
    aux = [(o, v) for o, t, v in e.dyn if t == DT_AUXILIARY]
    if aux:
        if len(aux) == 1 and e.string(aux[0][1]) == name:
            return elf
        raise ValueError(f"the binary already has DT_AUXILIARY {[e.string(v) for _, v in aux]}")
    so = [(o, v) for o, t, v in e.dyn if t == DT_SONAME]
    if len(so) != 1:
        raise ValueError(f"expected one DT_SONAME entry, found {len(so)}")
    entry, sval = so[0]
    old = e.string(sval)
    if len(name) > len(old):
        raise ValueError(f"libpython name {name!r} is longer than the soname {old!r} it replaces")
    lo, hi = sval, sval + len(old) + 1
    clash = [(who, o) for who, o in e.string_refs() if lo <= o < hi and not (who == f"dynamic tag {DT_SONAME:#x}")]
    if clash:
        raise ValueError(f"the soname's bytes are also used by {clash[:3]}: cannot overwrite them")
    out = bytearray(elf)
    struct.pack_into("<qQ", out, entry, DT_AUXILIARY, sval)
    start = e.strtab + sval
    out[start:start + len(old) + 1] = name.encode() + b"\0" * (len(old) + 1 - len(name))
    return bytes(out)


def libpython_exports(path) -> List[str]:
    """Symbols a shared libpython defines (for the collision check)."""
    return _Elf(Path(path).read_bytes()).exported()


def verify_auxiliary(before: bytes, after: bytes, name: str, libpython: Optional[str] = None) -> List[str]:
    """Problems with an ``add_auxiliary`` edit (empty list: it is exactly what it should be).

    Checks: no DT_SONAME left, one DT_AUXILIARY naming ``name`` exactly, only the entry and the
    old soname's bytes changed and nothing else referenced them, and the binary exports no
    symbol that libpython defines (glibc searches an auxiliary filtee first).  ``libpython``: a
    shared libpython file to check exports against (default: the building interpreter's, if any);
    without one, names starting with Py/_Py are taken as libpython's.
    """
    problems = []
    b, a = _Elf(before), _Elf(after)
    if any(t == DT_SONAME for _, t, _ in a.dyn):
        problems.append("DT_SONAME still present")
    aux = [a.string(v) for _, t, v in a.dyn if t == DT_AUXILIARY]
    if aux != [name]:
        problems.append(f"DT_AUXILIARY is {aux}, expected [{name!r}]")
    so = [(o, v) for o, t, v in b.dyn if t == DT_SONAME]
    if len(so) != 1 or len(before) != len(after):
        return problems + ["the edit changed the file's size or the original has no single DT_SONAME"]
    entry, sval = so[0]
    old_len = len(b.string(sval)) + 1
    allowed = set(range(entry, entry + 16)) | set(range(b.strtab + sval, b.strtab + sval + old_len))
    changed = [i for i in range(len(before)) if before[i] != after[i]] if before != after else []
    stray = [i for i in changed if i not in allowed]
    if stray:
        problems.append(f"{len(stray)} bytes changed outside the dynamic entry and the soname string "
                        f"(first at {stray[0]:#x})")
    users = [who for who, o in a.string_refs() if sval <= o < sval + old_len and not who.startswith("dynamic tag")]
    if users:
        problems.append(f"the overwritten string bytes are referenced by {sorted(set(users))}")
    exported = set(a.exported())
    lib = libpython or _own_libpython()
    if lib:
        both = exported & set(libpython_exports(lib))
        what = Path(lib).name
    else:
        both = {s for s in exported if s.startswith(("Py", "_Py"))}
        what = "the Py/_Py namespace"
    if both:
        problems.append(f"the binary exports {len(both)} symbols of {what}, e.g. {sorted(both)[:3]}")
    return problems


def _own_libpython() -> Optional[str]:
    libdir, so = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    if sysconfig.get_config_var("Py_ENABLE_SHARED") and libdir and so and (Path(libdir) / so).is_file():
        return str(Path(libdir) / so)
    return None


def requirements(elf: bytes) -> Dict[str, str]:
    """Minimum glibc, libstdc++ (GLIBCXX) and C++ ABI (CXXABI) versions the binary needs."""
    def key(v):
        return tuple(int(x) for x in re.findall(r"\d+", v))

    out = {}
    needs = [v for vs in _Elf(elf).version_needs().values() for v in vs]
    for prefix in ("GLIBC", "GLIBCXX", "CXXABI"):
        vs = [v for v in needs if re.fullmatch(prefix + r"_[0-9.]+", v)]
        if vs:
            out[prefix] = max(vs, key=key)
    return out


def main(argv=None) -> int:
    """``python -m vrtcosim.fmu_build.pythonfmu_patch FMU...``: patch each in place; an error is one line, exit 1."""
    for f in sys.argv[1:] if argv is None else argv:
        try:
            print(f, "patched" if patch_fmu(Path(f)) else "unchanged")
        except (VrtcosimError, OSError, zipfile.BadZipFile) as e:
            print(f"error: {f!r}: {e}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
