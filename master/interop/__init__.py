"""Running our FMUs and SSPs in other FMI tools (libcosim, ecos, fmpy's SSP runner)."""
