"""Rerun blueprints, one function per view set."""
