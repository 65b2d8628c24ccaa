"""Functional core: control laws, potentials and their design checks.

Nothing here does I/O, reads a clock or imports a transport. Every law is a pure
function of explicit state, parameters and step size, tagged with its equation in
Zhiyuan Li's 2013 dissertation.
"""
