"""Helpers shared by test modules (no tests here): a test module imports them as
``from helpers.cf import assert_cf_clean`` (``tests/`` is on the path).
"""
