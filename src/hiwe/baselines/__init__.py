"""The paper's comparison systems as methods of the evaluation harness (``hiwe eval --method NAME``).

- :mod:`hiwe.baselines.cap`: Code-as-Policies (the model writes a program over PRIVILEGED object states);
- :mod:`hiwe.baselines.voxposer`: VoxPoser (the model composes voxel value maps; a planner follows them);
- :mod:`hiwe.baselines.robopoint`: RoboPoint-style (the pointer, then one fixed primitive; no planning stage);
- :mod:`hiwe.baselines.interpreter`: the restricted interpreter the models' programs run in.

docs/baselines.md says what each one receives and how it differs from the original system.
"""
