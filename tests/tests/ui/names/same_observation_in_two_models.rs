estimator_core::model! {
    model A {
        states { x }
        process(dt) { x = x; }
        observation Pos() { p = x; }
    }
}

estimator_core::model! {
    model B {
        states { y }
        process(dt) { y = y; }
        observation Pos() { p = y; }
    }
}

fn main() {}
