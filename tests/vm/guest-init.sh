#!/bin/busybox sh
# /init of the micro-VM's initramfs (busybox, PID 1).
# Loads the kernel modules listed in /lib/modules/order, mounts the host's `/`
# over virtio-9p on /mnt, brings up lo, vcan0 and vcan1 (MTU 72, CAN FD), runs
# the host-written job script chrooted into /mnt and records its exit status
# in the run directory named by `pmsm_run=` on the kernel command line.
/bin/busybox mkdir -p /proc /sys /dev /mnt /sbin /usr/bin /usr/sbin
/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev

run=$(sed -n 's/.*pmsm_run=\([^ ]*\).*/\1/p' /proc/cmdline)
msize=$(sed -n 's/.*pmsm_msize=\([0-9]*\).*/\1/p' /proc/cmdline)

halt_with() {
    echo "run-in-vcan-vm guest: $1"
    if [ -d "/mnt$run" ]; then
        echo "$1" > "/mnt$run/guest-error"
        sync
    fi
    poweroff -f
}

while read -r module; do
    insmod "/lib/modules/$module" || halt_with "insmod $module failed"
done < /lib/modules/order

mount -t 9p -o "trans=virtio,version=9p2000.L,msize=${msize:-512000}" hostroot /mnt \
    || halt_with "cannot mount the host root over 9p"
[ -d "/mnt$run" ] || halt_with "run directory $run not visible in the guest"

mount -t proc proc /mnt/proc
mount -t sysfs sysfs /mnt/sys
mount -t devtmpfs devtmpfs /mnt/dev
mkdir -p /mnt/dev/pts /mnt/dev/shm
mount -t devpts devpts /mnt/dev/pts
mount -t tmpfs tmpfs /mnt/dev/shm
mount -t tmpfs tmpfs /mnt/run

ip link set lo up || halt_with "cannot bring up lo"
for ifname in vcan0 vcan1; do
    ip link add "$ifname" type vcan || halt_with "cannot create $ifname"
    ip link set "$ifname" mtu 72 || halt_with "cannot set $ifname MTU to 72 (CAN FD)"
    ip link set "$ifname" up || halt_with "cannot bring up $ifname"
done

echo "run-in-vcan-vm guest: ready"
chroot /mnt /bin/sh "$run/job.sh" > "/mnt$run/stdout" 2> "/mnt$run/stderr" < /dev/null
echo $? > "/mnt$run/status"
sync
poweroff -f
