# Example CI workflow: stop a planner change that makes a trajectory jerk,
# stall at A or B, or break a joint limit, before it reaches the arm.
# `rig check SCENARIO` checks the plan without simulating (seconds). Every
# scenario is gated even when one fails, and the JUnit files (each failing
# check, segment, joint and time; each [expect] of the twin run) show in the
# CI UI as a test report.
name: rig smoothness gate
on: [push, pull_request]
permissions:
  contents: read
  checks: write          # the test-report step publishes a check run
jobs:
  gate:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
          cache-dependency-path: setup.cfg
      - run: pip install .
      - name: gate the plans every scenario would send to the arm
        run: |
          mkdir -p gate
          status=0
          for s in seed_fixed lift_sag_fixed drag_fixed rest_to_rest_line_fixed loose_pick_fixed; do
            rig check "$s" --junit "gate/$s.xml" || status=1
          done
          exit $status
      - name: run the fixed plan on the twin, headless
        if: always()
        run: rig run seed_fixed --out runs/seed_fixed --quiet --junit gate/run_seed_fixed.xml
      - name: publish the JUnit reports
        if: always()
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: gate/*.xml
          check_name: rig gate
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: rig-gate
          path: |
            gate/
            runs/
