//! USB CDC-ACM (usb-device + usbd-serial) as the application's [`ByteLink`].
//!
//! Drop policy when the host port is closed: `write` takes **nothing** while
//! the device is not configured or the host has not raised DTR (no terminal
//! open). The bytes stay in the application's bounded queue, which drops whole
//! sample frames once it is full and reports them as `FramesDropped` (with seq
//! gaps) when the host opens the port again. The sampler never waits for USB.

use laxity_firmware::traits::ByteLink;
use stm32f4xx_hal::otg_fs::{UsbBus, USB};
use usb_device::device::{UsbDevice, UsbDeviceState};
use usbd_serial::SerialPort;

/// The USB bus type of this board.
pub type Bus = UsbBus<USB>;

/// The CDC link: the USB device and its serial class.
pub struct UsbLink {
    dev: UsbDevice<'static, Bus>,
    serial: SerialPort<'static, Bus>,
}

impl UsbLink {
    /// Wrap a built device and its serial class.
    pub fn new(dev: UsbDevice<'static, Bus>, serial: SerialPort<'static, Bus>) -> Self {
        Self { dev, serial }
    }

    /// Service the USB stack (enumeration, endpoints). Call often (< 1 ms).
    pub fn service(&mut self) {
        self.dev.poll(&mut [&mut self.serial]);
    }

    /// Whether a host has the port open (configured and DTR set).
    pub fn is_open(&self) -> bool {
        self.dev.state() == UsbDeviceState::Configured && self.serial.dtr()
    }
}

impl ByteLink for UsbLink {
    fn write(&mut self, bytes: &[u8]) -> usize {
        if !self.is_open() || bytes.is_empty() {
            return 0;
        }
        // Ok(n) or WouldBlock (endpoint buffer full): never block.
        self.serial.write(bytes).unwrap_or(0)
    }

    fn read(&mut self, buf: &mut [u8]) -> usize {
        self.serial.read(buf).unwrap_or(0)
    }
}
