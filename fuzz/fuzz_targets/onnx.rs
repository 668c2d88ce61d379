#![no_main]
#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(
    init: {
        // `TractModel::from_onnx_bytes` answers a panic inside tract with the model's parse
        // error (`catch_unwind`), as the device does; libFuzzer's own hook would abort first.
        // This hook stays quiet instead. A panic that escapes the load still ends the run:
        // libfuzzer-sys aborts on any unwind out of the target.
        std::panic::set_hook(Box::new(|_| {}));
    },
    |data: &[u8]| harness::onnx(data)
);
