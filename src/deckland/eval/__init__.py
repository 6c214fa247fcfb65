"""Scenarios, Monte Carlo campaigns, metrics, reports and detector evaluation."""
