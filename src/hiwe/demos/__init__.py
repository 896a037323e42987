"""Demonstrations: record successful episodes (:mod:`hiwe.demos.collect`), their keyframes
(:mod:`hiwe.demos.keyframes`), and the dataset formats policies train on (:mod:`hiwe.demos.export`)."""
