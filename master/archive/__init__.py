"""Reading untrusted archives and the binaries they hold.

:mod:`.zipsafe`: zip archives (FMUs, SSPs) -- checked member names, bounded sizes and ratios, streamed
extraction; :mod:`.elf`: an FMU's shared library checked before it is loaded.
"""
from vrtcosim.archive.elf import ELF_MACHINES, check_elf
from vrtcosim.archive.zipsafe import ArchiveError, Limits, MiB, SafeArchive, check_member_name, safe_extract

__all__ = ["ArchiveError", "Limits", "MiB", "SafeArchive", "check_member_name", "safe_extract",
           "ELF_MACHINES", "check_elf"]
