//! `psvmark` without a command opens the app; without a display it explains
//! the commands instead of failing to open a window.

use assert_cmd::Command;

#[test]
fn no_command_without_a_display_prints_help() {
    let output = Command::cargo_bin("psvmark").unwrap().env_remove("DISPLAY").env_remove("WAYLAND_DISPLAY").output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stderr.contains("no display"), "{stderr}");
    assert!(stdout.contains("app") && stdout.contains("Open the labeling app"), "{stdout}");
}

#[test]
fn app_help_names_the_folder_argument() {
    let output = Command::cargo_bin("psvmark").unwrap().args(["app", "--help"]).output().unwrap();
    assert!(output.status.success());
    assert!(String::from_utf8_lossy(&output.stdout).contains("bundled samples"));
}
