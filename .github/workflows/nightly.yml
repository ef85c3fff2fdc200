# Nightly: each preset end to end, then the paired regression report against that preset's
# committed baseline (`results/baselines/<preset>.json`, each a `results.json` of a run on main
# at the revision it names in `results/baselines/README.md`). The run folder (without the
# rendered dataset), the markdown and the HTML comparison are kept as an artifact whatever the
# outcome; a job fails when `bench compare` finds a regression (exit 1) or refuses the pair
# (exit 2: another configuration, seed or schema, i.e. the baseline must be regenerated).
name: nightly

on:
  schedule:
    - cron: "0 2 * * *"
  workflow_dispatch:

jobs:
  preset:
    strategy:
      fail-fast: false
      matrix:
        preset: [smoke, quick, paper]
    runs-on: ubuntu-latest
    timeout-minutes: 360
    env:
      CARGO_TERM_COLOR: never
      PRESET: ${{ matrix.preset }}
      RUN_DIR: results/nightly-${{ matrix.preset }}
      BASELINE: results/baselines/${{ matrix.preset }}.json
    steps:
      - uses: actions/checkout@v4

      - uses: dtolnay/rust-toolchain@master
        with:
          toolchain: "1.95"

      - uses: actions/cache@v4
        with:
          path: |
            ~/.cargo/registry
            ~/.cargo/git
            target
          key: nightly-${{ runner.os }}-${{ hashFiles('Cargo.lock') }}

      - name: Build bench
        run: cargo build --release --bin bench

      - name: Run the preset
        run: cargo run --release --bin bench -- run --preset "$PRESET" --out "$RUN_DIR"

      - name: Compare against the preset's baseline
        run: |
          set -o pipefail
          if [ ! -f "$BASELINE" ]; then
            echo "::error::$BASELINE is not committed yet; nothing to compare against"
            exit 1
          fi
          cargo run --release --bin bench -- compare "$BASELINE" "$RUN_DIR" \
            --html "$RUN_DIR/compare.html" | tee "$RUN_DIR/compare.md"
          cat "$RUN_DIR/compare.md" >> "$GITHUB_STEP_SUMMARY"

      - name: Keep the run folder and the report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: nightly-${{ matrix.preset }}-${{ github.run_id }}
          path: |
            ${{ env.RUN_DIR }}
            !${{ env.RUN_DIR }}/scenes
          if-no-files-found: warn
          retention-days: 30
