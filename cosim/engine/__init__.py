"""The co-simulation engine: systems of FMU instances, the lockstep master, runs across processes.

It knows FMUs, connections and simulation time; never vehicles, scenarios or the paper's laws.
"""
