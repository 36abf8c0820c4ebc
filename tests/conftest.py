"""Shared by every test folder: ``hil_testkit`` (beside this file) is importable from all."""
