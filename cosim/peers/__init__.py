"""Other co-simulation masters that fly our FMUs: libcosim (OSP, libcosimpy) and Ecos (ecospy).

Both are optional (the `test` extra installs them); each module imports its library only
when called.  `ecos.import_ecospy` loads the TBB runtime Ecos needs first.
"""
