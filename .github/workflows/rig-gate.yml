# Example CI workflow: stop a planner change that makes a trajectory jerk,
# stall at A or B, or break a joint limit, before it reaches the arm.
# `rig check SCENARIO` checks the plan without simulating (seconds); the
# JUnit files show each failing check, segment, joint and time in the CI UI.
name: rig smoothness gate
on: [push, pull_request]
jobs:
  gate:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - run: pip install .
      - name: gate the plans every scenario would send to the arm
        run: |
          mkdir -p gate
          for s in seed_fixed lift_sag_fixed drag_fixed rest_to_rest_line_fixed loose_pick_fixed; do
            rig check "$s" --junit "gate/$s.xml"
          done
      - name: run the fixed plan on the twin, headless
        run: rig run seed_fixed --out runs/seed_fixed --quiet
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: rig-gate
          path: |
            gate/
            runs/
