"""Shipped in every FMU as ``<pkg>/_prelude.py``; the entry module runs it before numpy is imported.

A C host ``dlopen()``s the FMU ``RTLD_LOCAL``, so the libpython it pulls in (DT_AUXILIARY) is
invisible to C extensions (numpy, math) loaded later.  ``make_libpython_global`` re-opens the
running libpython ``RTLD_NOLOAD | RTLD_GLOBAL`` through the import machinery's own dlopen (no
ctypes: itself a C extension).  The running libpython is the file mapped at ``id(None)``; when that
is the host executable (the interpreter is linked into it) nothing is done.  Built-in modules only.
"""
import sys


def running_libpython():
    """Path of the shared libpython this interpreter runs from, or None if it is in the executable."""
    addr = id(None)  # _Py_NoneStruct: inside the interpreter's own data segment
    try:
        with open("/proc/self/maps", "rb") as f:
            for line in f:
                parts = line.split(None, 5)
                lo, hi = parts[0].split(b"-")
                if int(lo, 16) <= addr < int(hi, 16):
                    path = parts[5].strip().decode("utf-8", "replace") if len(parts) > 5 else ""
                    name = path.rsplit("/", 1)[-1]
                    return path if name.startswith("libpython") and ".so" in name else None
    except (OSError, ValueError, IndexError):
        return None
    return None


def make_libpython_global():
    """Promote the running libpython to RTLD_GLOBAL; returns its path, or None (nothing to do)."""
    path = running_libpython()
    if path is None:
        return None
    import _imp
    import posix
    from importlib.machinery import ModuleSpec

    flags = sys.getdlopenflags()
    sys.setdlopenflags(posix.RTLD_NOW | posix.RTLD_GLOBAL | posix.RTLD_NOLOAD)
    try:
        _imp.create_dynamic(ModuleSpec("_vrtcosim_libpython", None, origin=path))
    except ImportError:
        pass  # expected: libpython has no PyInit_ function; the dlopen has happened
    finally:
        sys.setdlopenflags(flags)
    return path


def check_numpy(numpy):
    """Raise ImportError if ``numpy`` is only an empty namespace package (a folder without numpy)."""
    if getattr(numpy, "__file__", None) is None:
        where = ", ".join(getattr(numpy, "__path__", [])) or "?"
        raise ImportError(f"No module named 'numpy' (only an empty folder at {where})", name="numpy")


#: why libpython could not be made global, if it could not (a failed import then names it)
LIBPYTHON_FAILURE = []


def note_libpython_failure(exc):
    """Record why :func:`make_libpython_global` failed; not fatal (a Python host needs none of it)."""
    LIBPYTHON_FAILURE.append(f"{type(exc).__name__}: {exc}")


def import_failure(exc, model, module=None):
    """One line for a failed import: the module, this interpreter, and the fix."""
    lines = [s.strip() for s in str(exc).splitlines() if s.strip()]
    why = next((s for s in lines if "rror was:" in s or "undefined symbol" in s), lines[0] if lines else "")
    name = getattr(exc, "name", None) or module or "a module"
    return (f"{model} FMU: cannot import {name} ({why}) "
            f"in Python {' '.join(sys.version.split())} with sys.prefix={sys.prefix}; fix: give the host a "
            f"CPython 3 whose site-packages has {name} (set PYTHONHOME=<prefix> and LD_LIBRARY_PATH=<prefix>/lib "
            f"for a Python in its own prefix, or PYTHONPATH=<folder holding {name}>); see "
            "documentation/externalDependencies.txt"
            + (f" (libpython could not be made global: {LIBPYTHON_FAILURE[0]})" if LIBPYTHON_FAILURE else ""))


def report_import_failure(exc, model, module=None):
    """The line of :func:`import_failure`, also written to stderr: a host that has logging off (FMI 2.0
    restricts only debug logging) or never prints the FMU's log still shows why instantiation failed."""
    line = import_failure(exc, model, module)
    try:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):  # no usable stderr (closed, None): the logged line remains
        pass
    return line
