add_library(m3vs_testing STATIC testing.cc)
target_include_directories(m3vs_testing PUBLIC ${PROJECT_SOURCE_DIR}/src ${PROJECT_SOURCE_DIR})
target_link_libraries(m3vs_testing PUBLIC GTest::gtest ${TORCH_LIBRARIES})
m3vs_use_pch(m3vs_testing)

# End-to-end tests over several modules (they sit above every module they use).
if(NOT M3VS_TORCH_ONLY)
  m3vs_add_test(integration_test TORCH SRCS
    learning_test.cc
    precision_test.cc
    real_scan_test.cc
    DEPS m3vs_train m3vs_infer m3vs_eval m3vs_synth m3vs_data
  )
endif()

# The report page draws its cloud (docs/report.md): `m3vs reconstruct` on the small synthetic
# scan of the CLI tests, then scripts/check-summary-page.sh screenshots summary.html#viewer-only
# in headless Chromium (skipped, code 77, without one; `install-deps.sh --tests` installs it).
# The negative checks run it on copies of the page whose cloud data is missing or empty: it must
# fail there, or a pass would prove nothing.
if(NOT M3VS_TORCH_ONLY)
  set(page_dir ${PROJECT_BINARY_DIR}/summary_page_rec)
  set(check_page ${PROJECT_SOURCE_DIR}/scripts/check-summary-page.sh)
  add_test(NAME summary_page_reconstruct
      COMMAND $<TARGET_FILE:m3vs_cli> reconstruct ${PROJECT_BINARY_DIR}/cli_small/scan1
              --checkpoint ${PROJECT_SOURCE_DIR}/models/m3vs-synthetic.ckpt
              --out ${page_dir} --num-depth 48 --interval-scale 4.24)
  set_tests_properties(summary_page_reconstruct PROPERTIES
      FIXTURES_REQUIRED cli_small_scan FIXTURES_SETUP summary_page)
  add_test(NAME summary_page_screenshot
      COMMAND bash ${check_page} ${page_dir}/summary.html
              --screenshot ${PROJECT_BINARY_DIR}/summary_page_screenshot.png)
  set_tests_properties(summary_page_screenshot PROPERTIES
      FIXTURES_REQUIRED summary_page SKIP_RETURN_CODE 77
      PASS_REGULAR_EXPRESSION "check-summary-page: OK"
      SKIP_REGULAR_EXPRESSION "check-summary-page: SKIP")
  # $1 the page folder, $2 the copy, $3 the check, $4 what to do with cloud.js.
  set(broken_page [==[set -e
      rm -rf "$2"
      mkdir -p "$2/viewer"
      cp "$1/summary.html" "$2/"
      cp "$1/viewer/viewer.js" "$2/viewer/"
      if [ "$4" = empty ]
      then
        printf '%s\n' 'window.M3VS_CLOUD = {"format": "m3vs-cloud-1", "count": 0, "total": 0,' \
            '"min": [0, 0, 0], "max": [0, 0, 0], "colors": null, "positions": ""}' \
            > "$2/viewer/cloud.js"
      fi
      exec bash "$3" "$2/summary.html"]==])
  foreach(variant missing empty)
    add_test(NAME summary_page_screenshot_cloud_${variant}
        COMMAND bash -c "${broken_page}" _ ${page_dir} ${PROJECT_BINARY_DIR}/summary_page_${variant}
                ${check_page} ${variant})
    set_tests_properties(summary_page_screenshot_cloud_${variant} PROPERTIES
        FIXTURES_REQUIRED summary_page
        PASS_REGULAR_EXPRESSION "check-summary-page: FAIL: no 3D view fills the window"
        FAIL_REGULAR_EXPRESSION "check-summary-page: OK"
        SKIP_REGULAR_EXPRESSION "check-summary-page: SKIP")
  endforeach()
endif()

# Training survives faults (scripts/soak-train.sh, docs/reliability.md "Faults"): 4 kill -9 at
# seeded moments, each resumed with --resume; every checkpoint left resumes like the reference,
# the logs equal an uninterrupted run's, a second writer is refused, a full disk under a checkpoint
# exits 1. The full soak is `scripts/soak-train.sh 30`.
if(NOT M3VS_TORCH_ONLY)
  add_test(NAME soak_train_short
      COMMAND env M3VS=$<TARGET_FILE:m3vs_cli> bash ${PROJECT_SOURCE_DIR}/scripts/soak-train.sh 4
              ${PROJECT_BINARY_DIR}/soak_train_short)
  set_tests_properties(soak_train_short PROPERTIES TIMEOUT 600
      PASS_REGULAR_EXPRESSION "soak-train: OK")
  # Data-parallel faults under a real torchrun (scripts/torchrun-faults.sh, docs/reliability.md
  # "Distributed faults"): rank 1 killed, then stopped; rank 0 stops with the collective's error,
  # and a torchrun --resume logs the uninterrupted run's rows; then rank 1 of 2, and rank 2 of 3,
  # killed under --max_restarts=1 with --auto-resume, which torchrun restarts to the same rows.
  # About 60-100 s (30 of them torchrun's grace before it SIGKILLs the stopped rank); skipped
  # without torchrun.
  add_test(NAME torchrun_faults
      COMMAND env M3VS=$<TARGET_FILE:m3vs_cli> bash ${PROJECT_SOURCE_DIR}/scripts/torchrun-faults.sh
              ${PROJECT_BINARY_DIR}/torchrun_faults)
  set_tests_properties(torchrun_faults PROPERTIES TIMEOUT 400 PROCESSORS 2
      PASS_REGULAR_EXPRESSION "torchrun-faults: OK"
      SKIP_REGULAR_EXPRESSION "torchrun-faults: skipped")
endif()
