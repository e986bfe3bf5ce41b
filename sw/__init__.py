"""Localization math: pure, vectorized numpy functions over arrays of measures, in SI units."""
