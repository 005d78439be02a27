"""Shared libraries checked before ``dlopen``: a truncated or foreign binary is a message, not a signal."""
from __future__ import annotations

import os
import platform
import stat
import struct
import sys
from pathlib import Path
from typing import Optional

from vrtcosim.archive.zipsafe import ArchiveError

#: ELF e_machine of the machines a binary can be loaded on, by ``platform.machine()``
ELF_MACHINES = {"x86_64": 62, "amd64": 62, "aarch64": 183, "arm64": 183, "i386": 3, "i686": 3, "armv7l": 40,
                "ppc64le": 21, "s390x": 22, "riscv64": 243}


def check_elf(path, what: Optional[str] = None, error: type = None) -> Path:
    """Refuse a shared library that would crash the process when loaded (instead of a message).

    Checked before ``dlopen``: the ELF magic, class (32/64-bit) and byte order of this process, the
    machine (architecture), a shared object, the program and section header tables and every
    segment's file extent inside the file (a truncated binary is mapped past its end: SIGBUS).
    """
    error = error or ArchiveError
    path = Path(path)
    where = what or f"shared library {str(path)!r}"  # ``what``: how the caller names the file
    try:
        st = os.stat(path)
    except OSError as e:
        raise error(f"{where}: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{where} is not a regular file")
    size = st.st_size
    with open(path, "rb") as f:
        head = f.read(64)
        if len(head) < 52 or head[:4] != b"\x7fELF":
            raise error(f"{where} is not an ELF shared library ({size} bytes, no ELF header)")
        cls, data = head[4], head[5]
        bits = 8 * struct.calcsize("P")
        if cls not in (1, 2) or (64 if cls == 2 else 32) != bits:
            raise error(f"{where} is a {64 if cls == 2 else 32 if cls == 1 else '?'}-bit binary; this "
                        f"process is {bits}-bit")
        if data not in (1, 2) or ("little" if data == 1 else "big") != sys.byteorder:
            raise error(f"{where} has the wrong byte order for this machine")
        e = "<" if data == 1 else ">"
        if cls == 2:
            (e_type, e_machine, _v, _entry, phoff, shoff, _fl, _eh, phentsize, phnum, shentsize,
             shnum, _shstr) = struct.unpack(e + "HHIQQQIHHHHHH", head[16:64])
        else:
            (e_type, e_machine, _v, _entry, phoff, shoff, _fl, _eh, phentsize, phnum, shentsize,
             shnum, _shstr) = struct.unpack(e + "HHIIIIIHHHHHH", head[16:52])
        want = ELF_MACHINES.get(platform.machine().lower())
        if want is not None and e_machine != want:
            raise error(f"{where} is built for another architecture (ELF machine {e_machine}; this machine "
                        f"{platform.machine()} is {want})")
        if e_type != 3:  # ET_DYN
            raise error(f"{where} is not a shared object (ELF type {e_type})")
        if phnum == 0 or phentsize < (56 if cls == 2 else 32) or phoff + phnum * phentsize > size:
            raise error(f"{where} is truncated or corrupt: its program headers end past the file's {size} bytes")
        if shoff and shnum and shoff + shnum * shentsize > size:
            raise error(f"{where} is truncated: its section headers end past the file's {size} bytes")
        f.seek(phoff)
        table = f.read(phnum * phentsize)
        for i in range(phnum):
            ent = table[i * phentsize:(i + 1) * phentsize]
            if cls == 2:
                p_type, _flags, p_offset, _va, _pa, p_filesz, p_memsz = struct.unpack(e + "IIQQQQQ", ent[:48])
            else:
                p_type, p_offset, _va, _pa, p_filesz, p_memsz = struct.unpack(e + "IIIIII", ent[:24])
            if p_type == 1 and (p_offset + p_filesz > size or p_filesz > p_memsz):  # PT_LOAD
                raise error(f"{where} is truncated or corrupt: segment {i} ends at byte {p_offset + p_filesz}, "
                            f"the file has {size}")
    return path
