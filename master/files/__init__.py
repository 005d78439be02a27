"""One safe writer and one safe reader for every file a command writes or reads from a user.

Writing (:mod:`.writing`, re-exported): :func:`check_output` (no symlink, no non-regular file, no input of the command -- a folder
input stands for every file in it -- and no other output of it), :func:`replace_at_end` (a new file +
rename), :class:`StreamFile` (whole rows; cut back to the last whole row on a write error),
:func:`lock_folder` (``flock`` on the folder itself: no lock file) and :func:`output_folder` (a journal
marks the folder incomplete until the final manifest; stale files of an earlier run removed).
Reading (:mod:`.reading`, re-exported): :func:`open_input`/:func:`read_input`/:func:`read_text`: regular
files only (a FIFO never blocks), the size bounded before reading, a UTF-8 BOM tolerated.  Numbers as typed
(:mod:`.numbers`, re-exported): :func:`strict_float`, :func:`strict_int`.  More: docs/security.md.

This package imports nothing of the project: every layer may use it.
"""
from vrtcosim.files.numbers import is_integer_text, is_number_text, strict_float, strict_int
from vrtcosim.files.reading import (
    DEFAULT_MAX_BYTES,
    InputError,
    MiB,
    check_input,
    file_kind,
    open_input,
    read_input,
    read_text,
)
from vrtcosim.files.writing import (
    JOURNAL,
    MANIFEST,
    MAX_INPUT_FILES,
    OutputError,
    StreamFile,
    check_output,
    folder_state,
    input_files,
    lock_folder,
    lock_holder,
    make_folder,
    output_folder,
    replace_at_end,
    transactional,
    write_bytes,
    write_json,
    write_text,
)

__all__ = ["transactional", "strict_float", "strict_int", "is_number_text", "is_integer_text", "OutputError",
           "InputError", "check_output", "input_files", "replace_at_end", "write_bytes", "write_text", "write_json",
           "StreamFile", "lock_folder", "output_folder", "folder_state", "open_input", "read_input", "read_text",
           "check_input", "JOURNAL", "MANIFEST", "make_folder", "MiB", "DEFAULT_MAX_BYTES", "file_kind",
           "MAX_INPUT_FILES", "lock_holder"]
