"""The conformance suite: one set of black-box checks, run against the emulator and against PX4 SITL.

A package so that its conftest is ``conformance.conftest``, not a second module named ``conftest`` that would
shadow ``tests/conftest.py`` for the tests that import helpers from it.
"""
