"""Scores and what is said of them: normalisation, IQM and POI with both bootstrap
intervals, the claims, the report's tables and plots, and the dream panels."""
