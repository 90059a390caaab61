"""Planner service: risk-assessed constrained FM* on a chart; publishes usv/plan/path and answers
plan queries on it.
"""
