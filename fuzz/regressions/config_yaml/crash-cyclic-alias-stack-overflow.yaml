# scal¥¥¥¥¥¥¥¥¥¥e:t
a~chors: &a {:0x f: *a
}
r`f: *a
bolck: |
lnluxt
