# Nightly grids: run through the cache, build the reports, compare with the previous night.
# The nightly folder is kept between runs as a cache artifact so unchanged cells are reused and
# yesterday's summary is there to compare with; the job fails (exit 1) on a regression.
name: nightly
on:
  schedule:
    - cron: "17 2 * * *"   # every night at 02:17 UTC
  workflow_dispatch: {}
jobs:
  nightly:
    runs-on: ubuntu-latest
    timeout-minutes: 90
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - uses: actions/cache@v4
        with:
          path: nightly
          key: nightly-${{ github.run_id }}
          restore-keys: nightly-
      - name: install
        run: pip install -c constraints.txt '.[test,dask]'
      - name: timed checks (a deliberately 2x slower LLR query must fail the comparison)
        run: REWARDLAB_NIGHTLY_PERF=1 python -m pytest -n 0 tests/perf/test_perfwatch.py
      - name: the checks CI makes on one plugin, for the others (tests marked nightly)
        run: REWARDLAB_NIGHTLY=1 python -m pytest -m nightly
      - name: nightly grids
        run: rewardlab nightly engel2014 --out nightly --progress lines
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: nightly-report
          path: nightly/2*/
